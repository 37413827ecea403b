"""Offline gait design (paper §IV): motion capture → joint angles, stance-pinned models,
the two-domain DirectCollocation, verification. The simulation never imports it."""
