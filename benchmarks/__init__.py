"""Benchmarks of issue 7: ``python -m benchmarks [--quick] [--only NAME]``.

Control tick (update in place vs rebuilt QP), simulation real-time factor, gait solve
(``bench_gait``), peak memory of a 20-step run, and the cost against the step count.
"""
