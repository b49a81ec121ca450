"""``goalswap agent SCENARIO --id I``: one follower as a standalone asyncio process.

A thin adapter: it moves bytes between zenoh (agent/runtime/endpoints.py), the vehicle's
MAVLink link (agent/runtime/vehicle.py) and the pure decisions — the follower core
(agent/follower.py), the offboard supervisor (agent/offboard.py), the swap protocol
(agent/runtime/swapper.py over agent/core), holds and ground commands (agent/hold.py), the
leader watch (agent/leader_watch.py), which streams to keep (agent/streams.py), timing
(agent/timing.py) and loop statistics (agent/loop_stats.py).

Tasks (one TaskGroup): ``control`` (the fixed-rate tick: poll the zenoh rings, supervise
the vehicle, run the follower core, send the setpoint, publish the estimate),
``telemetry`` (~10 Hz; the leader watch at ~5 Hz), ``heartbeat`` (1 Hz MAVLink heartbeat
to the vehicle) and ``signals``. Swap messages and ground commands are no task's: their
zenoh callback wakes the loop, which handles them at once (:meth:`Agent._on_arrival`).
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import logging
import math
import os
import signal
import sys
import time
from collections import Counter
from typing import Any

from agent.core.assignment import InstantSchedule
from agent.core.control import lyapunov_v
from agent.core.safety import InterventionTracker
from agent.core.swap_types import LocalView, Phase
from agent.follower import FollowerCore, TickResult
from agent.hold import HoldControl
from agent.leader_watch import LeaderWatch
from agent.loop_stats import LoopReport, LoopStats
from agent.offboard import OffboardState, OffboardSupervisor
from agent.placement import Placement, brake_accel
from agent.presence import Presence
from agent.runtime.agent_args import parse_agent_args
from agent.runtime.auctioneer import Auctioneer, auction_wanted
from agent.runtime.duplicate import alive_holders, refuse_duplicate, wait_s_for
from agent.runtime.endpoints import AgentEndpoints
from agent.runtime.event_outbox import EventOutbox, has_router
from agent.runtime.hops import send_stamp
from agent.runtime.inbox import Inbox
from agent.runtime.supervised import SupervisedVehicle
from agent.runtime.swapper import SwapAdapter
from agent.runtime.ticker import run_ticks
from agent.runtime.tickprof import TickProfile
from agent.runtime.vehicle import VehicleLink
from agent.runtime.zsession import close_or_exit, open_session
from agent.streams import beacon_every, position_rate_hz, ready_token_wanted, wants_leader_stream
from agent.timing import FIELD_RETRANSMIT_MAX_S, field_swap_timers
from gscommon.binding import COMMAND_AHEAD_US
from gscommon.ids import AgentId, SlotIndex
from gscommon.keys import CellGrid, Keys
from gscommon.kinds import EventKind, SlotState, format_vehicle
from gscommon.scenario import Scenario
from gscommon.wire import (
    Command,
    CommandAck,
    Estimate,
    Event,
    Telemetry,
    WireError,
    encode,
    encode_estimate,
)

__all__ = ["Agent", "main"]

OWN_POSITION_MAX_AGE_S = 0.5  # older: zero acceleration, no estimate broadcast
# the lease our zenoh session announces: a hung agent's alive/<id> token goes after this
# long (a killed one's at once, with its TCP connection), as the leader's does
LEASE_MS = 2000
JOIN_BEACON_PERIODS = 10  # the join phase listens this many beacon periods (>= 0.5 s)

log = logging.getLogger("goalswap.agent")


def _now_us() -> int:
    return time.time_ns() // 1000


class Agent:
    """The follower process' I/O around :class:`FollowerCore`."""

    io: AgentEndpoints  # from attach() on
    inbox: Inbox
    link: VehicleLink  # from run() on
    vehicle: SupervisedVehicle

    def __init__(self, sc: Scenario, agent_id: int, args: argparse.Namespace) -> None:
        self.sc, self.id, self.args = sc, AgentId(agent_id), args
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
        self.hold = HoldControl(sc.assignment.enabled and not args.no_ga,
                                args.leader_loss_action)
        self.leader_watch = LeaderWatch(args.leader_loss_s)
        self.stats = LoopStats(time.monotonic(), time.process_time())
        self._t_start = time.monotonic()
        self._beacon_every = beacon_every(self.rate_hz, args.beacon_hz)
        self.placement = Placement(join_s=max(0.5, JOIN_BEACON_PERIODS / args.beacon_hz))
        self.presence = Presence(sc.n_agents, agent_id)
        for other, present in self.presence.everyone():  # nobody is present until its
            self.core.slots.set_present(other - 1, present)  # alive and ready tokens come
        self._vehicle_ready = False  # the vehicle side of the ready/<id> token
        self._n_ticks = 0
        prof_s = os.environ.get("GOALSWAP_TICK_PROFILE")
        self._prof = TickProfile(float(prof_s)) if prof_s else None
        self.swapper = SwapAdapter(self.core, self._send_swap, self._event,
                                   field_swap_timers(self.rate_hz, self._beacon_every),
                                   feed_period_s=1.0,
                                   retransmit_max_s=FIELD_RETRANSMIT_MAX_S)
        self._instants = InstantSchedule.of(sc.assignment)
        # the auction policy's mission-start auction (agent/runtime/auctioneer.py)
        self.auction = (Auctioneer(self.core, self._put_auction, self._event)
                        if auction_wanted(self.core, args.no_ga) else None)
        self._p: tuple[float, ...] = (0.0,) * sc.dim
        self._v: tuple[float, ...] = (0.0,) * sc.dim
        self._have_state = False
        self._last_e = (0.0, 0.0)
        self._zero3 = (0.0, 0.0, 0.0)
        self._u_cmd: tuple[float, ...] = ()  # the acceleration commanded (broadcast as u)
        self._stamp_us = int(round(self.period_s * 1e6))  # publish time = stamp - h

    def attach(self, io: AgentEndpoints) -> None:
        """Use ``io``'s zenoh entities (run() opens them; tests pass fakes)."""
        self.io = io
        self.inbox = Inbox(io, self.id, self.counters, self._prof,
                           impair=getattr(self.args, "impair", None), faults=self.core.faults,
                           report=self._forged, ahead_us=COMMAND_AHEAD_US,
                           clock_s=time.monotonic)
        # events raised while the router is gone go out late (agent/runtime/event_outbox.py)
        self.outbox = EventOutbox(io.ev_pub.put, has_router(io.session, self.args.mode),
                                  _now_us)

    @property
    def assignment_on(self) -> bool:
        return self.hold.assignment_on

    @property
    def holding(self) -> bool:
        return self.hold.holding

    # ------------------------------------------------------------------ messages
    def _event(self, kind: EventKind, **data: Any) -> None:
        log.info("event %s %s", kind, data)
        self.outbox.publish(Event(self.id, _now_us(), kind, data))

    def _forged(self, key: str, reason: str) -> None:
        """A message whose claimed sender is not its key's (at most once per key per s)."""
        self._event(EventKind.FAULT, what="sender mismatch", key=key[-80:], detail=reason)

    def _watch_leader(self, t: float) -> None:
        """Feed the leader watch (the leader's samples, token and events) and carry out a
        hold it decides."""
        w = self.leader_watch
        self.inbox.feed_leader_watch(w, self.core.leader, t)
        what = w.poll(t)
        for kind, data in w.take_events():
            self._event(kind, **data)
        if what is not None and (cmd := self.hold.on_leader_decision(what, t)) is not None:
            self.link.send_command(cmd)
            self.counters[f"hold_{what}"] += 1

    def _on_command(self, cmd: Command) -> None:
        """Act on a ground command; ack it now, or (resume/hold/land) once the vehicle's
        heartbeat shows what it did (:meth:`_settle_command`, agent/hold.py)."""
        t = time.monotonic()
        out = self.hold.on_command(cmd.cmd, cmd.seq, t, self.leader_watch.refuse_resume,
                                   self.sup.state, self.sup.status, cmd.arm, self.sup.flew)
        if not out.repeat:
            if out.ground:
                self.sup.hold_on_ground(t)
            if out.send is not None:
                self.link.send_command(out.send)
            if out.resume:
                self.sup.resume(t, arm=out.arm)
            self._event(EventKind.COMMAND, cmd=cmd.cmd, seq=cmd.seq, arm=cmd.arm)
        if not out.wait:
            self.io.ack_pub.put(encode(CommandAck(self.id, cmd.cmd, cmd.seq, out.ok,
                                                  out.detail)))

    def _settle_command(self, t: float) -> None:
        if (a := self.hold.settle(t, self.sup.state, self.sup.status)) is not None:
            self.io.ack_pub.put(encode(CommandAck(self.id, a.cmd, a.seq, a.ok, a.detail)))

    def _put_auction(self, payload: bytes) -> None:
        self.io.auction_pub.put(payload)
        self.counters["auction_tx"] += 1

    def _on_auction(self) -> None:
        """Mission-start auction messages arrived (handled now, like swap messages)."""
        auc = self.auction
        if auc is not None and not auc.finished and self.io.auction_sub is not None:
            self._guard_auction(lambda: auc.drain(self.io.auction_sub))

    def _auction_tick(self) -> None:
        auc = self.auction
        if auc is None or auc.finished or self.io.auction_sub is None:
            return
        # the freeze waits for the join phase (agent/placement.py): an agent that has not
        # placed itself yet would take the first applied claims it hears (epoch 1) for a
        # mission already under way; no agent applies before every agent's record, so
        # before every agent holds its slot
        ready = (self._have_state and self.sup.state is OffboardState.OFFBOARD
                 and self.placement.state is SlotState.HELD)

        def step() -> None:
            auc.drain(self.io.auction_sub)
            auc.tick(self._p, self._v, ready)

        self._guard_auction(step)

    def _guard_auction(self, step: Any) -> None:
        """The auction is an optimisation of the start: whatever goes wrong in it ends it
        (this agent keeps its claim, the online exchanges run), never the process."""
        try:
            step()
        except Exception as exc:  # noqa: BLE001 - see the docstring
            assert self.auction is not None
            log.exception("auction")
            self.counters["auction_error"] += 1
            self.auction.fail(f"{type(exc).__name__}: {exc}")

    def _send_swap(self, dest: int, msg: Any, reliable: bool) -> None:
        # the send stamp rides as the attachment: per-hop latency (agent/runtime/hops.py)
        self.io.swap_pub(dest, reliable).put(encode(msg), attachment=send_stamp(_now_us()))
        self.counters["swap_tx"] += 1

    # ------------------------------------------------------------------ the tick
    def _poll(self, now_us: int) -> None:
        inbox, core = self.inbox, self.core
        for kind, agent, up in inbox.tokens():
            if kind == "alive" and not up:
                # park first: it reads the claim our view holds (a commit the agent had not
                # broadcast yet, FollowerCore.park) before forget drops it
                if core.park(agent, now_us):  # its vehicle stays an obstacle
                    self._event(EventKind.NEIGHBOUR_LEFT, agent=agent)
                self.swapper.forget(agent)
            if (change := self.presence.token(kind, agent, up)) is not None:
                core.slots.set_present(agent - 1, change[1])
                self._event(EventKind.NEIGHBOUR_PRESENT if change[1]
                            else EventKind.NEIGHBOUR_ABSENT, agent=agent)
        for tel in inbox.telemetry():  # joining: every agent's claim
            core.slots.learn(tel.agent - 1, tel.slot, tel.epoch)
        for ld in inbox.leader_states():
            core.on_leader(ld, now_us)
        for est in inbox.estimates(now_us, core.latest, self._stamp_us):
            self._on_estimate(est, now_us)
        # normally handled on arrival already (_on_arrival); left-overs here
        self._protocol_in(now_us, "tick")

    def _protocol_in(self, now_us: int, path: str) -> None:
        """Drain the swap inbox and the ground commands (``path``: who drains, counted)."""
        t = now_us * 1e-6
        n = 0
        views: list[LocalView] = []

        def view() -> LocalView:  # built once per drain (its inputs do not change), and only
            if not views:         # if a PREPARE needs it (SwapAdapter.on_swap)
                views.append(self.swapper.view(t, self._p, self._v))
            return views[0]

        for sw in self.inbox.swaps():
            n += 1
            self.swapper.on_swap(t, sw, view)
        for cmd in self.inbox.commands(now_us):
            self._on_command(cmd)
        if n:
            self.counters["swap_rx"] += n
            self.counters[f"swap_rx_{path}"] += n

    def _on_arrival(self) -> None:
        """A swap message or a ground command arrived (agent/runtime/endpoints.py
        ``Arrivals``): handled now, on the event loop's thread between ticks, with a fresh
        clock; the machine's sends go out from here. Estimates wait for the tick."""
        try:
            self._protocol_in(_now_us(), "arrival")
        except WireError as exc:  # our own message failed to encode (NaN state)
            self.counters["encode_error"] += 1
            log.error("arrival: %s", exc)

    def listen_on_arrival(self, loop: asyncio.AbstractEventLoop) -> None:
        """From now on the swap inbox and the commands wake ``loop`` (run() once the vehicle
        link is up: a command may need it)."""
        self.io.swap_sub.wake_with(loop, self._on_arrival)
        self.io.cmd_sub.wake_with(loop, self._on_arrival)
        if self.io.auction_sub is not None:
            self.io.auction_sub.wake_with(loop, self._on_auction)

    def _on_estimate(self, msg: Estimate, now_us: int) -> None:
        # published at stamp - h (the broadcast carries x(t + h), see follower.py)
        self.stats.estimate((now_us - msg.t_us + self._stamp_us) * 1e-3)
        if self.core.on_estimate(msg, now_us):
            self.swapper.on_estimate(now_us * 1e-6, msg, self.placement.counts_as_present)
            self.io.swap_pub(msg.agent, True)  # declared long before a swap needs it

    def _follow_streams(self) -> None:
        self.io.follow_neighbours(self.core.neighbours())
        ld = self.core.leader
        self.io.running = ld is not None and ld.running  # declarations counted _pre / _run
        change = self.io.follow_leader(wants_leader_stream(
            ld is not None, ld is not None and ld.running, self.core.leader_linked))
        if change is not None:
            self.counters[change] += 1

    def _vehicle(self, t: float) -> None:
        ws = self.vehicle.poll(t)
        self._have_state = ws is not None and t - ws[2] < OWN_POSITION_MAX_AGE_S
        if ws is not None and self._have_state:
            self._p, self._v = ws[0][: self.sc.dim], ws[1][: self.sc.dim]

    def _state_changed(self, before: OffboardState, now: OffboardState) -> None:
        self._event(EventKind.VEHICLE, state=now.value, was=before.value)
        if now is OffboardState.STREAMING:  # the vehicle is there: ask for what we need
            self.link.request_position_rate(position_rate_hz(self.rate_hz))
        self._vehicle_ready = ready_token_wanted(now, self._vehicle_ready)
        self._place(time.monotonic(), _now_us())

    def _place(self, t: float, now_us: int) -> None:
        """The slot state (agent/placement.py) and what follows from it: the ready/<id>
        token, the telemetry subscription of the join phase, its events."""
        core, pl = self.core, self.placement
        ld = core.leader
        pl.update(t, core.slots, vehicle_ready=self.sup.state is OffboardState.OFFBOARD,
                  running=ld is not None and ld.running,
                  in_transaction=self.swapper.sm.phase is not Phase.IDLE,
                  cost=self._slot_cost if ld is not None else None,
                  hop_path=core.leader_hops(now_us) >= 0)
        if pl.has_events:
            for kind, data in pl.take_events():
                self._event(kind, **data)
        self.io.set_ready(self._vehicle_ready and pl.counts_as_present)
        self.io.follow_telemetry(not pl.counts_as_present)

    def _slot_cost(self, k: int) -> float:
        """What taking slot ``k`` costs a joining follower: its vehicle's distance from that
        goal around the leader's newest position."""
        ld = self.core.leader
        assert ld is not None
        return math.dist(self._p, [g + o for g, o in zip(self.sc.goals[k], ld.p, strict=True)])

    def _assignment(self, now_us: int) -> None:
        """Protocol timers every tick; an instant t_k when the mission clock crosses one."""
        instant = self._instants.crossed(self.core.mission_t_s)
        ok = (self.assignment_on and self._have_state and self.sup.flying
              and not self.holding and self.core.est_flat is not None
              and self.placement.counts_as_present)
        # a vehicle that cannot fly its slot (not in OFFBOARD, held, no position, no slot)
        # neither initiates nor votes YES: it could not fly to a goal it took
        self.swapper.sm.available = ok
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
        self._auction_tick()  # before the slot state: a result applied shows this tick
        self._place(t, now_us)
        if prof:
            prof.mark("vehicle_rx")
        accel = self._step(now_us) if self._have_state else self._zero3
        if self.sup.streams_setpoints:
            self.link.send_accel(accel, int(t * 1000))
        self._u_cmd = accel[: self.sc.dim]
        if prof:
            prof.mark("setpoint_tx")
        self._follow_streams()
        if self._have_state:
            self._publish(now_us)
        if prof:
            prof.mark("publish")
            if self.stats.n_loops % 100 == 0 and (txt := prof.report()) is not None:
                log.info("%s", txt)

    def _step(self, now_us: int) -> tuple[float, ...]:
        """Core, collision filter and swap protocol for one tick: the acceleration to fly."""
        prof = self._prof
        res = self.core.tick(now_us, self._p, self._v)
        self._last_e = (res.e1_norm, res.e2_norm)
        for kind, data in self.core.watch.take_events():  # the estimate failsafe
            self._event(kind, **data)
        flying = self.hold.flies_formation(self.sup.flying)
        flies = flying and self.placement.flies and self.core.watch.flies
        if res.running and flies:
            self._track_safety(res)
        elif (end := self.safety.close(self.core.mission_t_s)) is not None:
            self._event(end[0], **end[1], neighbour=0)  # stopped while giving way
        if prof:
            prof.mark("core")
        accel: tuple[float, ...] = self._zero3
        if res.running:
            self._assignment(now_us)
            if flies:
                accel = (*res.u.tolist(), 0.0)[:3]
            elif flying:  # no slot, a lost conflict, no leader path, an estimate failsafe:
                # brake and hold
                accel = (*brake_accel(self._v), 0.0)[:3]
        if prof:
            prof.mark("swap")
        return accel

    def _publish(self, now_us: int) -> None:
        io = self.io
        io.cells.update(self._p)
        payload = encode_estimate(*self.core.estimate_fields(
            now_us, self._p, self._v, self.core.hears(now_us), self.swapper.lock, self._u_cmd))
        if self._prof:
            self._prof.mark("encode")
        io.ctl_pub.put(payload)
        self._n_ticks += 1
        if self._n_ticks % self._beacon_every == 0:
            io.cells.publish(self._p, payload)

    def _track_safety(self, res: TickResult) -> None:
        """The filter's interventions as events (start, end) and its state for telemetry."""
        self._closest_m = res.closest_m if math.isfinite(res.closest_m) else -1.0
        change = self.safety.update(self.core.mission_t_s, res.safety_active, res.closest_m,
                                    res.correction_m_s2)
        if change is not None:
            kind, data = change
            self._event(kind, **data, neighbour=res.closest_agent)

    # ------------------------------------------------------------------ tasks
    async def control_loop(self) -> None:
        """The fixed-rate tick until ``stop`` (agent/runtime/ticker.py)."""
        if rephased := await run_ticks(self.period_s, self._on_tick, self.stop):
            self.counters["rephase"] += rephased

    def _on_tick(self, late_s: float) -> None:
        self.stats.tick(late_s * 1e3)
        try:
            self._tick()
        except WireError as exc:  # our own message failed to encode (NaN state)
            self.counters["encode_error"] += 1
            log.error("tick: %s", exc)

    async def telemetry_loop(self) -> None:
        n = 0
        while not self.stop.is_set():
            await asyncio.sleep(0.1)
            n += 1
            now = time.monotonic()
            rep = self.stats.report(now, time.process_time())
            if n % 2 == 0:
                self._watch_leader(time.monotonic())
            self._settle_command(now)
            self.outbox.flush()
            if (cmd := self.hold.retry(now, self.sup.state)) is not None:
                self.link.send_command(cmd)
                self._event(EventKind.COMMAND_RETRY, cmd=cmd, attempt=self.hold.retries)
            self.io.tel_pub.put(encode(self._telemetry(rep)))

    def _telemetry(self, rep: LoopReport) -> Telemetry:
        e1, e2 = self._last_e
        status = self.link.state.status
        state = self.hold.vehicle_state(self.sup.state, self.sup.taken_over)
        vehicle = (format_vehicle(state, status.armed, status.main_mode, status.sub_mode)
                   if status else format_vehicle(state))
        slot, nbrs = SlotIndex(self.core.slot), tuple(map(AgentId, self.core.neighbours()))
        return Telemetry(self.id, _now_us(), slot, self.core.epoch, e1, e2,
                         lyapunov_v(e1, e2), self.core.estimation_error(), nbrs,
                         rep.loop_hz, rep.late_p50_ms,
                         rep.late_p99_ms, rep.rx_per_s, vehicle[:200], self.hold.assignment_on,
                         rep.lat_p50_ms, rep.lat_p99_ms, rep.cpu_pct, self.safety.active,
                         self._closest_m, self.placement.state.value,
                         self.placement.leader_path)

    async def run(self) -> int:
        args = self.args
        loop = asyncio.get_running_loop()
        session = open_session(args.mode, connect=args.zenoh, listen=args.listen,
                               lease_ms=LEASE_MS, creds=args.creds)
        try:  # before anything is declared or published (agent/runtime/duplicate.py)
            refuse_duplicate(lambda: alive_holders(session, self.keys.alive(self.id)),
                             self.id, wait_s_for(LEASE_MS))
        except BaseException:  # a duplicate, or Ctrl-C while waiting for a dead one's token
            close_or_exit(session, "goalswap agent", code=2)
            raise
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self.stop.set)
        with AgentEndpoints(session, self.keys, self.id, self.grid, self.counters,
                            auction=self.auction is not None) as io:
            self.attach(io)
            async with VehicleLink(args.mavlink, self.id, key=args.mavlink_key,
                                   counters=self.counters) as link:
                self.link = link
                self.vehicle = SupervisedVehicle(link, self.sup, self._event, self.counters,
                                                 self._state_changed, self._prof)
                self.listen_on_arrival(loop)
                await self._fly()
        return 0

    async def _fly(self) -> None:
        self._event(EventKind.AGENT_START, slot=self.core.slot + 1, mavlink=self.args.mavlink)
        # everything allocated so far (modules, scenario, zenoh objects) lives as long as
        # the process: keep it out of the collector's full passes
        gc.collect()
        gc.freeze()
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self.control_loop(), name="control")
            tg.create_task(self.telemetry_loop(), name="telemetry")
            tg.create_task(self.vehicle.heartbeats(self.stop), name="heartbeat")
            tg.create_task(self.stop.wait(), name="signals")
        await self.vehicle.shutdown(self._vehicle)
        wall = time.monotonic() - self._t_start
        arrivals = [("swap", self.io.swap_sub), ("cmd", self.io.cmd_sub)]
        if self.io.auction_sub is not None:
            arrivals.append(("auction", self.io.auction_sub))
        for name, arr in arrivals:
            self.counters[f"{name}_wakeups"] = arr.wakeups  # event-loop wake-ups on arrival
            if arr.dropped:
                self.counters[f"{name}_inbox_dropped"] = arr.dropped
        if (bo := self.swapper.backoff) is not None and bo.held:
            self.counters["swap_retx_held"] = bo.held  # repeats the backoff held back
        self._event(EventKind.AGENT_STOP, vehicle=self.sup.state.value,
                    faults=self._faults(), counters=dict(self.counters),
                    swap_hops=self.inbox.hops.as_dict(),
                    cpu_process_pct=round(100 * time.process_time() / wall, 2),
                    cpu_main_thread_pct=round(100 * time.thread_time() / wall, 2),
                    wall_s=round(wall, 1))


    def _faults(self) -> dict[str, int]:
        """The follower's fault counters, with the claims its slot view refused from swap
        messages (the estimates' are counted by the core: both are ``epoch_jump``)."""
        out = dict(self.core.faults)
        if jumps := self.core.slots.epoch_jumps:
            out["epoch_jump"] = out.get("epoch_jump", 0) + jumps
        return out


def main(argv: list[str] | None = None) -> int:
    sc, args = parse_agent_args(argv)
    return asyncio.run(Agent(sc, args.id, args).run())


if __name__ == "__main__":
    sys.exit(main())
