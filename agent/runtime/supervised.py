"""The vehicle's MAVLink link (agent/runtime/vehicle.py) driven by the offboard supervisor
(agent/offboard.py): heartbeats go in, the commands the supervisor decides go out, a
command the vehicle refuses becomes a ``command_rejected`` event, and every state change is
reported to ``on_change(before, now)``. No decisions here."""

from __future__ import annotations

import asyncio
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from agent.offboard import OffboardState, OffboardSupervisor, command_rejected
from agent.runtime.tickprof import TickProfile
from agent.runtime.vehicle import VehicleLink
from gscommon.kinds import EventKind

__all__ = ["SupervisedVehicle"]

SHUTDOWN_WAIT_S = 3.0


class SupervisedVehicle:
    def __init__(self, link: VehicleLink, sup: OffboardSupervisor, emit: Callable[..., None],
                 counters: Counter[str],
                 on_change: Callable[[OffboardState, OffboardState], None],
                 prof: TickProfile | None = None) -> None:
        self.link, self.sup, self.emit, self.counters = link, sup, emit, counters
        self.on_change, self.prof = on_change, prof
        self._problem: str | None = None

    def poll(self, t: float) -> tuple[tuple[float, ...], tuple[float, ...], float] | None:
        """Read what the vehicle sent, run the supervisor at ``t``, send what it decides;
        the vehicle's newest (p, v, receive time) in the paper frame, or None."""
        n = self.link.poll()
        if self.prof:
            self.prof.count("datagrams", n)
        st = self.link.state
        if self.link.problem != self._problem:  # e.g. a signing key mismatch, once each
            self._problem = self.link.problem
            if self._problem is not None:
                self.emit(EventKind.FAULT, what="mavlink link", detail=self._problem[:200])
        while st.acks:
            command, result = st.acks.pop(0)
            if command_rejected(result):
                self.counters["command_rejected"] += 1
                self.emit(EventKind.COMMAND_REJECTED, command=command, result=result,
                          state=self.sup.state.value)
        if st.new_heartbeat and st.status is not None:
            st.new_heartbeat = False
            before = self.sup.state
            self.sup.heartbeat(t, st.status, self.link.setpoint_stream_s(t))
            self._changed(before)
        before = self.sup.state
        for cmd in self.sup.tick(t):
            self.link.send_command(cmd)
            self.counters[f"cmd_{cmd}"] += 1
        self._changed(before)
        return self.link.world_state()

    def _changed(self, before: OffboardState) -> None:
        if self.sup.state is not before:
            self.on_change(before, self.sup.state)

    async def shutdown(self, poll: Callable[[float], Any]) -> None:
        """Command hold/land (``--on-exit``) and wait, at most ``SHUTDOWN_WAIT_S``, until
        the vehicle confirms; ``poll(t)`` runs a round meanwhile, zero acceleration goes
        out every 50 ms."""
        t = time.monotonic()
        self.sup.request_stop(t)
        deadline = t + SHUTDOWN_WAIT_S
        while self.sup.state is not OffboardState.STOPPED and time.monotonic() < deadline:
            poll(time.monotonic())
            self.link.send_accel((0.0, 0.0, 0.0), int(time.monotonic() * 1000))
            await asyncio.sleep(0.05)

    async def heartbeats(self, stop: asyncio.Event) -> None:
        """Our 1 Hz HEARTBEAT to the vehicle until ``stop``."""
        while not stop.is_set():
            self.link.send_heartbeat()
            await asyncio.sleep(1.0)
