"""LTM-APF formation guidance for fixed-wing UAVs over MAVLink."""

__version__ = "0.1.0"
