"""Models from parameters: Winter's anthropometrics, the AMPRO3 prosthesis, URDF generation,
model error."""
