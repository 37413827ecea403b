"""Human-like gait (paper §IV): motion capture → Bézier outputs in a state-based
phase variable → two-domain hybrid-zero-dynamics optimization → gait files."""
