"""A lightweight MAVLink-speaking fixed-wing simulator that stands in for PX4 / ArduPlane.

Never imports `guidance`: the two meet only on the wire and in mission files.
"""

__version__ = "0.1.0"
