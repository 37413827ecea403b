"""Sensors and actuators between the plant and the prosthesis controller."""
