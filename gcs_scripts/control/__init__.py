"""Closed-loop control of the vehicle: the controller interface, the reference controller, loaders,
missions and the flights (lock step over MAVLink, or on vehicle.Simulation for one or N vehicles).
docs/control.md describes them."""
from .interface import Controller, ControllerError, FlatOutput

__all__ = ["Controller", "ControllerError", "FlatOutput"]
