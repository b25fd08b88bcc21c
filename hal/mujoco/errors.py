"""Typed errors of the MuJoCo simulator backend.

Every command a simulated device rejects raises a `CommandError` subclass and is counted by
that device (`rejected`); nothing of a rejected command is applied.
"""

from __future__ import annotations


class SimError(Exception):
    """Base class of the errors raised by `hal.mujoco`."""


class ScenarioError(SimError, ValueError):
    """A scenario file or mapping is missing, unreadable or invalid (the message names the
    field)."""


class CommandError(SimError, ValueError):
    """A device command was rejected and not applied."""


class CommandShapeError(CommandError):
    """A command vector has the wrong size."""


class NonFiniteCommandError(CommandError):
    """A command vector holds NaN or infinity."""


class CommandRangeError(CommandError):
    """A command is beyond the device limits by more than the clamping tolerance."""


class UnknownJointError(CommandError):
    """A command names joints the arm does not have, or leaves some out."""


class DeviceStateError(SimError, RuntimeError):
    """A device was used before `connect()` or after `close()` (commands so refused are
    counted as rejected too)."""


class SimulationFaultError(SimError, RuntimeError):
    """MuJoCo reported an unstable or non-finite state."""
