"""Experiments on the scenarios: compare (the paper's claims), robustness, the rate analysis,
the figures command."""
