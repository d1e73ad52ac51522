"""The contract every backend implements (the simulator, the CAN driver), and fault injection."""

from msk.backend.backend import Backend, Measurement

__all__ = ["Backend", "Measurement"]
