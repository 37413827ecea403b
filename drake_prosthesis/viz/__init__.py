"""What users look at: Meshcat replays and block diagrams."""
