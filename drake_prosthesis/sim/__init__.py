"""Running a scenario: typed scenario configs, build_diagram (the paper's Fig. 2), simulate,
metrics, disturbances."""
