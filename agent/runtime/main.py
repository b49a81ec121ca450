"""``goalswap agent SCENARIO --id I``: one follower as a standalone asyncio process.

Tasks (one TaskGroup): ``control`` (the fixed-rate tick: poll zenoh rings, supervise the
vehicle, run the follower core, send the setpoint, publish the estimate), ``telemetry``
(~10 Hz), ``heartbeat`` (1 Hz MAVLink heartbeat to the vehicle) and ``signals``. All
decisions live in agent/follower.py, agent/offboard.py and the swap protocol; this module
moves bytes. zenoh callbacks (liveliness only) append to a deque and return; samples are
read from RingChannels polled by the tick (the cheapest measured hand-off, no extra
thread wake-ups).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import gc
import logging
import math
import os
import signal
import sys
import time
from collections import Counter, deque
from typing import Any

import zenoh

from agent.core.assignment import InstantSchedule
from agent.core.control import lyapunov_v
from agent.core.safety import InterventionTracker
from agent.core.swap_types import SwapTimers
from agent.follower import FollowerCore, TickResult
from agent.leader_watch import LeaderWatch
from agent.offboard import OffboardState, OffboardSupervisor
from agent.runtime.agent_args import parse_agent_args
from agent.runtime.cells import CellSubscriptions
from agent.runtime.swapper import SwapAdapter
from agent.runtime.tickprof import TickProfile
from agent.runtime.vehicle import VehicleLink
from agent.runtime.zsession import close_or_exit, open_session
from gscommon.ids import AgentId, SlotIndex
from gscommon.keys import CellGrid, Keys, agent_of_key
from gscommon.kinds import EventKind, HoldCommand, HoldReason, VehicleState, format_vehicle
from gscommon.scenario import Scenario
from gscommon.wire import (
    Command,
    CommandAck,
    Estimate,
    Event,
    LeaderState,
    Swap,
    Telemetry,
    WireError,
    decode,
    encode,
    encode_estimate,
)

__all__ = ["Agent", "main"]

FIELD_VOTE_TIMEOUT_S = 0.25
FIELD_LOCK_TTL_S = 0.6
FIELD_STALE_BEACONS = 5.0  # a neighbour's beacon older than this many periods is not used

log = logging.getLogger("goalswap.agent")


def _now_us() -> int:
    return time.time_ns() // 1000


def _percentile(ordered: list[float], q: float) -> float:
    """numpy.percentile's default (linear) of an ascending non-empty list, without the
    array round trip (telemetry runs at 10 Hz over up to 2000 samples)."""
    pos = (len(ordered) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(ordered) - 1)
    return float(ordered[lo] + (ordered[hi] - ordered[lo]) * (pos - lo))


class Agent:
    """The follower process' I/O around :class:`FollowerCore`."""

    def __init__(self, sc: Scenario, agent_id: int, args: argparse.Namespace) -> None:
        self.sc = sc
        self.id = AgentId(agent_id)
        self.args = args
        self.rate_hz = args.rate_hz or sc.control.rate_hz
        self.period_s = 1.0 / self.rate_hz
        self.core = FollowerCore(sc, agent_id, self.period_s, stale_s=args.stale_ms / 1000.0,
                                 safety=False if args.no_safety else None)
        self.safety = InterventionTracker()
        self._closest_m = -1.0
        self.sup = OffboardSupervisor(on_exit=args.on_exit)
        self.keys = Keys(args.swarm)
        self.grid = CellGrid(sc.assignment.comm_range_m, sc.dim)
        self.stop = asyncio.Event()
        self.counters: Counter[str] = Counter()
        self.assignment_on = sc.assignment.enabled and not args.no_ga
        self.holding = False
        self.hold_cmd = HoldCommand.HOLD  # what holds the vehicle while ``holding``
        self.hold_reason: HoldReason | None = None  # and why (None: not holding)
        self._leader_liv: deque[bool] = deque()  # the leader's token: PUT True, DELETE False
        self.leader_watch = LeaderWatch(args.leader_loss_s)
        self._last_cmd: tuple[int, str] = (-1, "")
        self._hold_sent, self._hold_retries = 0.0, 0
        self._late_ms: deque[float] = deque(maxlen=200)
        self._rx_count = 0
        self._lat_ms: deque[float] = deque(maxlen=2000)
        self._cpu_prev = (time.monotonic(), time.process_time())
        self._t_start = time.monotonic()
        self._membership: deque[tuple[int, bool]] = deque()
        self._ready_token: Any = None
        self._beacon_every = max(1, round(self.rate_hz / args.beacon_hz))
        self._n_ticks = 0
        self._n_loops = 0
        prof_s = os.environ.get("GOALSWAP_TICK_PROFILE")
        self._prof = TickProfile(float(prof_s)) if prof_s else None
        self._ctl_subs: dict[int, Any] = {}
        self.leader_sub: Any = None  # declared in run(); None while not listening
        self.leader_liv_sub: Any = None
        self.leader_ev_sub: Any = None
        # broadcasts to the protocol arrive at the beacon rate: allow FIELD_STALE_BEACONS
        # beacon periods (0.25 s at 20 Hz). A loop on a loaded machine stalls for 100-200 ms
        # at mission start (docs/architecture-notes.md): with 2.5 periods a partner found
        # the stalled initiator's beacon stale and refused (assumption6) in the 0.2 s in
        # which Example 1's first exchange pays, and the run committed none. Votes: the same
        # stalls (seen: every vote in after 71 ms, a 100 ms timeout measured from the
        # instant's stamp expiring first), so the field allows 0.25 s (locks 0.6 s) — only
        # a failing transaction waits that long
        timers = SwapTimers(stale_after_s=max(0.05, FIELD_STALE_BEACONS * self._beacon_every
                                              / self.rate_hz),
                            vote_timeout_s=FIELD_VOTE_TIMEOUT_S, lock_ttl_s=FIELD_LOCK_TTL_S)
        self.swapper = SwapAdapter(self.core, self._send_swap, self._event, timers,
                                   feed_period_s=1.0)
        self._swap_pubs: dict[tuple[int, bool], Any] = {}
        self._instants = InstantSchedule(sc.assignment.start_s, sc.assignment.period_s)
        self._p: tuple[float, ...] = (0.0,) * sc.dim
        self._v: tuple[float, ...] = (0.0,) * sc.dim
        self._have_state = False
        self._last_e = (0.0, 0.0)
        self._followed: tuple[int, ...] | None = None
        self._zero3 = (0.0, 0.0, 0.0)
        self._stamp_us = int(round(self.period_s * 1e6))  # publish time = stamp - h

    # ------------------------------------------------------------------ zenoh plumbing
    def _on_alive(self, sample: zenoh.Sample) -> None:  # zenoh thread: hand over only
        agent = agent_of_key(str(sample.key_expr))
        if agent is not None:
            self._membership.append((agent, sample.kind == zenoh.SampleKind.PUT))

    def _on_leader_alive(self, sample: zenoh.Sample) -> None:  # zenoh thread: hand over
        self._leader_liv.append(sample.kind == zenoh.SampleKind.PUT)

    def _watch_leader(self, t: float) -> None:
        """Feed agent/leader_watch.py (the leader's token and events) and carry out what
        it decides: command the vehicle to ``--leader-loss-action`` (``mission_end``:
        hold). Called from the telemetry loop at ~5 Hz: nothing per control tick."""
        w = self.leader_watch
        ld = self.core.leader
        if ld is not None:
            w.observe(ld.running, ld.stamp_us - ld.t_us)
        while self._leader_liv:
            w.token(self._leader_liv.popleft(), t)
        sub = self.leader_ev_sub
        while sub is not None and (smp := sub.try_recv()) is not None:
            msg = self._decode(smp.payload.to_bytes())
            if isinstance(msg, Event) and msg.kind == EventKind.MISSION_START:
                w.mission_start(msg.t_us)
            elif isinstance(msg, Event) and msg.kind == EventKind.MISSION_END:
                w.mission_end()
        what = w.poll(t)
        for kind, data in w.take_events():
            self._event(kind, **data)
        if what is None:
            return
        if what is HoldReason.MISSION_END:
            action = HoldCommand.HOLD
        elif self.args.leader_loss_action == "none":
            return
        else:
            action = HoldCommand(self.args.leader_loss_action)
        if self.holding:  # a ground hold/land already holds it
            return
        self.holding, self.hold_cmd, self.hold_reason = True, action, what
        self._hold_sent, self._hold_retries = t, 0
        self.link.send_command(action)
        self.counters[f"hold_{what}"] += 1

    def _event(self, kind: EventKind, **data: Any) -> None:
        log.info("event %s %s", kind, data)
        self.ev_pub.put(encode(Event(self.id, _now_us(), kind, data)))

    def _decode(self, payload: bytes) -> Any:
        try:
            return decode(payload)
        except WireError as exc:
            self.counters["decode_error"] += 1
            if self.counters["decode_error"] <= 5 or self.counters["decode_error"] % 1000 == 0:
                log.warning("dropped a bad payload (%s); %d so far", exc,
                            self.counters["decode_error"])
            return None

    # ------------------------------------------------------------------ the tick
    def _poll(self, now_us: int) -> None:
        while self._membership:
            agent, up = self._membership.popleft()
            if agent == self.id:
                continue
            if not up:
                self.swapper.forget(agent)
                if self.core.latest.pop(agent, None) is not None:
                    self._event(EventKind.NEIGHBOUR_LEFT, agent=agent)
        lsub = self.leader_sub
        while lsub is not None and (smp := lsub.try_recv()) is not None:
            msg = self._decode(smp.payload.to_bytes())
            if isinstance(msg, LeaderState):
                self.core.on_leader(msg, now_us)
            elif msg is not None:
                self.counters["wrong_kind"] += 1
        ctl = self._ctl_subs
        for sub in self.cells.subs.values():
            while (smp := sub.try_recv()) is not None:
                # a control neighbour's beacon repeats what ctl/<id> brought this tick
                # (same stamp, dropped after decoding): skip it by the key's sender id
                sender = agent_of_key(str(smp.key_expr))
                if sender in ctl:
                    got = self.core.latest.get(sender)
                    # ... but only while ctl/<id> is delivering (a new subscription still
                    # propagating, or samples lost under DROP: the beacon bridges the gap)
                    if got is not None and now_us - got.rx_us <= 2 * self._stamp_us:
                        self.counters["beacon_of_ctl_neighbour"] += 1
                        continue
                self._on_estimate_payload(smp.payload.to_bytes(), now_us)
        for sub in ctl.values():
            while (smp := sub.try_recv()) is not None:
                self._on_estimate_payload(smp.payload.to_bytes(), now_us)
        while (smp := self.swap_sub.try_recv()) is not None:
            msg = self._decode(smp.payload.to_bytes())
            if isinstance(msg, Swap) and msg.dst == self.id:
                self.counters["swap_rx"] += 1
                self.swapper.on_swap(now_us * 1e-6, msg,
                                     self.swapper.view(now_us * 1e-6, self._p, self._v))
            elif msg is not None:
                self.counters["wrong_kind"] += 1
        while (smp := self.cmd_sub.try_recv()) is not None:
            msg = self._decode(smp.payload.to_bytes())
            if isinstance(msg, Command) and msg.target in (0, self.id):
                self._on_command(msg)

    def _on_estimate_payload(self, payload: bytes, now_us: int) -> None:
        if self._prof:
            self._prof.count("estimates")
        msg = self._decode(payload)
        if isinstance(msg, Estimate):
            self._rx_count += 1
            # published at stamp - h (the broadcast carries x(t + h), see follower.py)
            self._lat_ms.append((now_us - msg.t_us + self._stamp_us) * 1e-3)
            if self.core.on_estimate(msg, now_us):
                self.swapper.on_estimate(now_us * 1e-6, msg)
                if (msg.agent, True) not in self._swap_pubs:
                    # declared when first heard, long before a swap needs it: under load
                    # a put on a publisher declared that instant was seen to go missing
                    # (the first PREPARE of a run, then a vote timeout)
                    self._swap_pub(msg.agent, True)
        elif msg is not None:
            self.counters["wrong_kind"] += 1

    def _follow_neighbours(self) -> None:
        """Subscribe to the control-rate estimates of exactly the current control
        neighbours (they change with swaps); declare new before undeclaring old."""
        nbrs = self.core.neighbours()
        if nbrs == self._followed:
            return
        self._followed = nbrs
        want = set(nbrs)
        have = set(self._ctl_subs)
        if want == have:
            return
        for j in want - have:
            self._ctl_subs[j] = self.session.declare_subscriber(
                self.keys.ctl(j), zenoh.handlers.RingChannel(8))
        for j in have - want:
            self._ctl_subs.pop(j).undeclare()

    def _follow_leader(self) -> None:
        """Only a leader-linked slot (b_i = 1) listens to the leader once the mission runs
        (ARCHITECTURE.md): the others need its clock, which runs at wall rate from the
        first running sample on (FollowerCore extrapolates mission_t_s from it), and a
        100 Hz stream costs a zenoh wake-up per sample. Re-subscribed when a swap brings
        the agent into a leader-linked slot (the first samples arrive after the
        declaration has propagated; until then eq. (2) runs without the leader term, as
        for a lost sample)."""
        ld = self.core.leader
        want = ld is None or not ld.running or self.core.leader_linked
        if want and self.leader_sub is None:
            self.leader_sub = self.session.declare_subscriber(
                self.keys.leader(), zenoh.handlers.RingChannel(4))
            self.counters["leader_subscribe"] += 1
        elif not want and self.leader_sub is not None:
            self.leader_sub.undeclare()
            self.leader_sub = None
            self.counters["leader_unsubscribe"] += 1

    def _on_command(self, cmd: Command) -> None:
        ok, detail = True, ""
        t = time.monotonic()
        if cmd.seq == self._last_cmd[0] and cmd.cmd == self._last_cmd[1]:
            # a ground station repeating a command whose ack it missed: answer it again,
            # do not act (or log) twice
            self.ack_pub.put(encode(CommandAck(self.id, cmd.cmd, cmd.seq, True, "repeat")))
            return
        self._last_cmd = (cmd.seq, cmd.cmd)
        if cmd.cmd == "pause":
            self.assignment_on = False
        elif cmd.cmd == "resume" and (why := self.leader_watch.refuse_resume()):
            ok, detail = False, why  # re-engaging would fly without (or against) a reference
        elif cmd.cmd == "resume":
            self.assignment_on = self.sc.assignment.enabled and not self.args.no_ga
            self.holding, self.hold_reason = False, None
            self.sup.resume(t)
        elif cmd.cmd in ("hold", "land"):
            self.holding = True
            self.hold_cmd, self.hold_reason = HoldCommand(cmd.cmd), HoldReason.COMMANDED
            self._hold_sent, self._hold_retries = t, 0
            self.link.send_command(cmd.cmd)
        elif cmd.cmd == "start":
            detail = "start is the leader's"
        self._event(EventKind.COMMAND, cmd=cmd.cmd, seq=cmd.seq)
        self.ack_pub.put(encode(CommandAck(self.id, cmd.cmd, cmd.seq, ok, detail)))

    def _vehicle(self, t: float) -> None:
        n = self.link.poll()
        if self._prof:
            self._prof.count("datagrams", n)
        st = self.link.state
        while st.acks:
            command, result = st.acks.pop(0)
            if result != 0:  # MAV_RESULT_ACCEPTED = 0; PX4 says why not (1 rejected, 2 denied…)
                self.counters["command_rejected"] += 1
                self._event(EventKind.COMMAND_REJECTED, command=command, result=result,
                            state=self.sup.state.value)
        if st.new_heartbeat and st.status is not None:
            st.new_heartbeat = False
            before = self.sup.state
            self.sup.heartbeat(t, st.status)
            self._state_changed(before)
        before = self.sup.state
        for cmd in self.sup.tick(t):
            self.link.send_command(cmd)
            self.counters[f"cmd_{cmd}"] += 1
        self._state_changed(before)
        ws = self.link.world_state()
        if ws is not None and t - ws[2] < 0.5:
            self._p, self._v = ws[0][: self.sc.dim], ws[1][: self.sc.dim]
            self._have_state = True
        else:
            self._have_state = False

    def _state_changed(self, before: OffboardState) -> None:
        now = self.sup.state
        if now is before:
            return
        self._event(EventKind.VEHICLE, state=now.value, was=before.value)
        if now is OffboardState.STREAMING:  # the vehicle is there: ask for what we need
            self.link.request_position_rate(max(self.rate_hz, 50.0))
        if now is OffboardState.OFFBOARD and self._ready_token is None:
            self._ready_token = self.session.liveliness().declare_token(self.keys.ready(self.id))
        if now in (OffboardState.LOST_OFFBOARD, OffboardState.LINK_LOST,
                   OffboardState.FAILED) and self._ready_token is not None:
            self._ready_token.undeclare()
            self._ready_token = None

    def _swap_pub(self, dest: int, reliable: bool) -> Any:
        """The publisher of ``swap/<dest>``: BLOCK for protocol messages that must not
        vanish, DROP for the idempotent acks (one of each, keyed by both)."""
        pub = self._swap_pubs.get((dest, reliable))
        if pub is None:
            cc = zenoh.CongestionControl.BLOCK if reliable else zenoh.CongestionControl.DROP
            pub = self.session.declare_publisher(self.keys.swap(dest), congestion_control=cc,
                                                 priority=zenoh.Priority.INTERACTIVE_HIGH)
            self._swap_pubs[(dest, reliable)] = pub
        return pub

    def _send_swap(self, dest: int, msg: Any, reliable: bool) -> None:
        self._swap_pub(dest, reliable).put(encode(msg))
        self.counters["swap_tx"] += 1

    def _assignment(self, now_us: int) -> None:
        """Protocol timers every tick; an instant t_k when the mission clock crosses one."""
        instant = self._instants.crossed(self.core.mission_t_s)
        ok = (self.assignment_on and self._have_state and self.sup.flying
              and not self.holding and self.core.est_flat is not None)
        t = now_us * 1e-6
        # the view is what Algorithm 1 reads: built only at an instant that may lead to a
        # swap (most do not: see SwapAdapter.may_initiate); the timers need none
        go = instant and ok and self.swapper.may_initiate(t, self._p, self._v)
        self.swapper.on_tick(t, self.swapper.view(t, self._p, self._v) if go else None, go)

    def _tick(self) -> None:
        prof = self._prof
        if prof:
            prof.start()
        t = time.monotonic()
        now_us = _now_us()
        self._poll(now_us)
        if prof:
            prof.mark("poll")
        self._vehicle(t)
        if prof:
            prof.mark("vehicle_rx")
        accel = self._zero3
        if self._have_state:
            res = self.core.tick(now_us, self._p, self._v)
            self._last_e = (res.e1_norm, res.e2_norm)
            if res.running and self.sup.flying and not self.holding:
                self._track_safety(res)
            elif (end := self.safety.close(self.core.mission_t_s)) is not None:
                self._event(end[0], **end[1], neighbour=0)  # stopped while giving way
            if prof:
                prof.mark("core")
            if res.running:
                self._assignment(now_us)
                if self.sup.flying and not self.holding:
                    accel = (*res.u.tolist(), 0.0)[:3]
            if prof:
                prof.mark("swap")
        if self.sup.state not in (OffboardState.WAIT_HEARTBEAT, OffboardState.STOPPED):
            self.link.send_accel(accel, int(t * 1000))
        if prof:
            prof.mark("setpoint_tx")
        self._follow_neighbours()
        self._follow_leader()
        if self._have_state:
            self.cells.update(self._p)
            payload = encode_estimate(*self.core.estimate_fields(
                now_us, self._p, self._v, self.core.hears(now_us), self.swapper.lock))
            if prof:
                prof.mark("encode")
            self.ctl_pub.put(payload)
            self._n_ticks += 1
            if self._n_ticks % self._beacon_every == 0:
                self.cells.publish(self._p, payload)
        if prof:
            prof.mark("publish")
            if self._n_loops % 100 == 0 and (txt := prof.report()) is not None:
                log.info("%s", txt)

    def _track_safety(self, res: TickResult) -> None:
        """The filter's interventions as events (start, end) and its state for telemetry."""
        self._closest_m = res.closest_m if math.isfinite(res.closest_m) else -1.0
        change = self.safety.update(self.core.mission_t_s, res.safety_active, res.closest_m,
                                    res.correction_m_s2)
        if change is not None:
            kind, data = change
            self._event(kind, **data, neighbour=res.closest_agent)

    async def control_loop(self) -> None:
        """The fixed-rate tick until ``stop``. Each tick is a timer callback re-armed with
        ``loop.call_at`` at t0 + k h, not a coroutine around ``asyncio.sleep``: one
        event-loop iteration per tick instead of two and no Future per tick (bare 100 Hz
        loop measured here: 0.8 % of a core against 1.2 %). An exception other than our own
        encode error ends this task with it, as it would have from a coroutine."""
        loop = asyncio.get_running_loop()
        failed: asyncio.Future[None] = loop.create_future()
        period = self.period_s
        t_next = time.monotonic()  # the default loop's clock is time.monotonic
        handle: asyncio.TimerHandle | None = None

        def tick() -> None:
            nonlocal t_next, handle
            now = time.monotonic()
            self._late_ms.append(max(0.0, (now - t_next) * 1e3))
            self._n_loops += 1
            try:
                self._tick()
            except WireError as exc:  # our own message failed to encode (NaN state)
                self.counters["encode_error"] += 1
                log.error("tick: %s", exc)
            except Exception as exc:  # noqa: BLE001 - handed to the task, which raises it
                failed.set_exception(exc)
                return
            t_next += period
            if t_next < time.monotonic() - 10 * period:  # fell far behind: re-phase
                self.counters["rephase"] += 1
                t_next = time.monotonic()
            handle = loop.call_at(t_next, tick)

        handle = loop.call_at(t_next, tick)
        stopped = asyncio.ensure_future(self.stop.wait())
        try:
            await asyncio.wait((failed, stopped), return_when=asyncio.FIRST_COMPLETED)
        finally:
            if handle is not None:
                handle.cancel()
            stopped.cancel()
        if failed.done():
            failed.result()

    async def shutdown_vehicle(self) -> None:
        """Command hold/land and wait (bounded) until the vehicle confirms."""
        t = time.monotonic()
        self.sup.request_stop(t)
        deadline = t + 3.0
        while self.sup.state is not OffboardState.STOPPED and time.monotonic() < deadline:
            self._vehicle(time.monotonic())
            self.link.send_accel(self._zero3, int(time.monotonic() * 1000))
            await asyncio.sleep(0.05)

    async def telemetry_loop(self) -> None:
        """Telemetry at 10 Hz; the lateness and latency percentiles (sorting up to 2000
        samples) are recomputed at 2 Hz."""
        hist: deque[tuple[float, int, int]] = deque()  # (time, ticks, estimates received)
        pcts = (0.0, 0.0, -1.0, -1.0)
        n = 0
        while not self.stop.is_set():
            await asyncio.sleep(0.1)
            if n % 5 == 0:
                late = sorted(self._late_ms) or [0.0]
                lat = sorted(self._lat_ms) or [-1.0]
                pcts = (_percentile(late, 50), _percentile(late, 99), _percentile(lat, 50),
                        _percentile(lat, 99))
            n += 1
            now = time.monotonic()
            hist.append((now, self._n_loops, self._rx_count))
            while hist[0][0] < now - 1.05:
                hist.popleft()
            span = hist[-1][0] - hist[0][0]
            ticks = (hist[-1][1] - hist[0][1]) / span if span >= 0.5 else 0.0
            rx = (hist[-1][2] - hist[0][2]) / max(span, 0.1)
            e1, e2 = self._last_e
            status = self.link.state.status
            state = VehicleState(self.sup.state.value)
            if n % 2 == 0:
                self._watch_leader(time.monotonic())
            if (self.holding and self.hold_reason is not None
                    and self.sup.state is OffboardState.LOST_OFFBOARD):
                # left OFFBOARD on purpose (a ground command or our leader-loss failsafe),
                # not the vehicle's failsafe
                state = VehicleState.held(self.hold_cmd, self.hold_reason)
            elif self.holding and self.sup.state is OffboardState.OFFBOARD:
                # the vehicle has not switched yet: keep asking (bounded), and show it
                state = VehicleState.pending(self.hold_cmd)
                if now - self._hold_sent >= 1.0 and self._hold_retries < 5:
                    self._hold_retries += 1
                    self._hold_sent = now
                    self.link.send_command(self.hold_cmd)
                    self._event(EventKind.COMMAND_RETRY, cmd=self.hold_cmd,
                                attempt=self._hold_retries)
            vehicle = (format_vehicle(state, status.armed, status.main_mode, status.sub_mode)
                       if status else format_vehicle(state))
            wall0, cpu0 = self._cpu_prev
            wall1, cpu1 = time.monotonic(), time.process_time()
            cpu_pct = 100.0 * (cpu1 - cpu0) / max(wall1 - wall0, 1e-6)
            if wall1 - wall0 >= 1.0:
                self._cpu_prev = (wall1, cpu1)
            slot, nbrs = SlotIndex(self.core.slot), tuple(map(AgentId, self.core.neighbours()))
            msg = Telemetry(self.id, _now_us(), slot, self.core.epoch, e1, e2,
                            lyapunov_v(e1, e2), self.core.estimation_error(),
                            nbrs, float(ticks), pcts[0], pcts[1],
                            float(rx), vehicle[:200], self.assignment_on, pcts[2], pcts[3],
                            cpu_pct, self.safety.active, self._closest_m)
            self.tel_pub.put(encode(msg))

    async def heartbeat_loop(self) -> None:
        while not self.stop.is_set():
            self.link.send_heartbeat()
            await asyncio.sleep(1.0)

    async def run(self) -> int:
        args = self.args
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self.stop.set)
        self.session = open_session(args.mode, connect=args.zenoh, listen=args.listen)
        s = self.session
        k = self.keys
        drop, block = zenoh.CongestionControl.DROP, zenoh.CongestionControl.BLOCK
        self.token = s.liveliness().declare_token(k.alive(self.id))
        self.liv_sub = s.liveliness().declare_subscriber(k.alive("*"), self._on_alive,
                                                         history=True)
        self.leader_sub = s.declare_subscriber(k.leader(), zenoh.handlers.RingChannel(4))
        self.leader_liv_sub = s.liveliness().declare_subscriber(
            k.leader_alive(), self._on_leader_alive, history=True)
        self.leader_ev_sub = s.declare_subscriber(k.events("leader"),
                                                  zenoh.handlers.RingChannel(8))
        self.swap_sub = s.declare_subscriber(k.swap(self.id), zenoh.handlers.RingChannel(256))
        self.cmd_sub = s.declare_subscriber(k.cmd(), zenoh.handlers.RingChannel(16))
        self.tel_pub = s.declare_publisher(k.telemetry(self.id), congestion_control=drop)
        self.ev_pub = s.declare_publisher(k.events(self.id), congestion_control=block)
        self.ack_pub = s.declare_publisher(k.ack(self.id), congestion_control=block)
        self.cells = CellSubscriptions(s, k, self.grid, self.id)
        self.ctl_pub = s.declare_publisher(k.ctl(self.id), congestion_control=drop, express=True)
        try:
            async with VehicleLink(args.mavlink, self.id) as link:
                self.link = link
                self._event(EventKind.AGENT_START, slot=self.core.slot + 1, mavlink=args.mavlink)
                # everything allocated so far (modules, scenario, zenoh objects) lives as
                # long as the process: keep it out of the collector's full passes
                gc.collect()
                gc.freeze()
                async with asyncio.TaskGroup() as tg:
                    tg.create_task(self.control_loop(), name="control")
                    tg.create_task(self.telemetry_loop(), name="telemetry")
                    tg.create_task(self.heartbeat_loop(), name="heartbeat")
                    tg.create_task(self.stop.wait(), name="signals")
                await self.shutdown_vehicle()
                wall = time.monotonic() - self._t_start
                self._event(EventKind.AGENT_STOP, vehicle=self.sup.state.value,
                            faults=dict(self.core.faults), counters=dict(self.counters),
                            cpu_process_pct=round(100 * time.process_time() / wall, 2),
                            cpu_main_thread_pct=round(100 * time.thread_time() / wall, 2),
                            wall_s=round(wall, 1))
        finally:
            self.cells.close()
            for ent in (self.liv_sub, self.leader_liv_sub, self.leader_ev_sub, self.leader_sub,
                        self.swap_sub, self.cmd_sub,
                        self.tel_pub, self.ev_pub, self.ack_pub, self.token, self.ctl_pub,
                        *self._swap_pubs.values(), *self._ctl_subs.values()):
                if ent is None:
                    continue
                with contextlib.suppress(Exception):
                    ent.undeclare()
            if self._ready_token is not None:
                with contextlib.suppress(Exception):
                    self._ready_token.undeclare()
            close_or_exit(s, f"agent{self.id}")
        return 0


def main(argv: list[str] | None = None) -> int:
    sc, args = parse_agent_args(argv)
    return asyncio.run(Agent(sc, args.id, args).run())


if __name__ == "__main__":
    sys.exit(main())
