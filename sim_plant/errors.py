"""Exceptions of the plant package. :class:`PlantError` and its subclasses are input errors the
CLI prints as one line (exit 2); :class:`IllegalTransition` is a bug and keeps its traceback."""

from __future__ import annotations

from gscommon.errors import GoalswapError

__all__ = ["IllegalTransition", "ParamRejected", "PlantConfigError", "PlantError",
           "PortInUseError", "SetpointRejected"]


class PlantError(GoalswapError):
    """Base of every error the plant raises on purpose."""


class PlantConfigError(PlantError):
    """A command-line option or key file that does not validate."""


class PortInUseError(PlantError):
    """A UDP port the plant must bind is taken (often by a plant left running)."""

    def __init__(self, host: str, port: int, vehicle_id: int, link: str, reason: str) -> None:
        self.host = host
        self.port = port
        self.vehicle_id = vehicle_id
        self.link = link
        super().__init__(f"cannot bind UDP {host}:{port} ({link} link of vehicle {vehicle_id}): "
                         f"{reason} - is another plant or PX4 SITL still running?")


class IllegalTransition(RuntimeError):
    """A state-machine trigger that the transition table does not allow from this state: a
    bug in the plant, not bad input (the commander checks triggers first), so not a
    :class:`PlantError`: it keeps its traceback."""

    def __init__(self, machine: str, state: str, trigger: str) -> None:
        self.machine = machine
        self.state = state
        self.trigger = trigger
        super().__init__(f"{machine}: trigger {trigger} is illegal in state {state}")


class SetpointRejected(PlantError):
    """A SET_POSITION_TARGET_* that cannot be obeyed at all (bad mask, frame, NaN...)."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


class ParamRejected(PlantError):
    """A PARAM_SET the vehicle refuses (wrong type, not finite, out of range, a failsafe
    action the plant cannot fly): the value stays as it was."""

    def __init__(self, name: str, reason: str) -> None:
        self.name = name
        self.reason = reason
        super().__init__(f"{name}: {reason}")
