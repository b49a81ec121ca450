"""The plant process: all hosted vehicles, their links, and the wall-clock loop (adapter).

Loop (single thread, ``selectors``):

1. run every physics step that is due on the wall clock at the fixed step ``dt`` (default
   1 kHz), vectorised over all vehicles: :class:`World.step` under the virtual input u,
   which the position controller recomputes at ``control_rate_hz`` (250 Hz; PX4's position
   loop runs at 50-250 Hz too) and holds in between; every ``physics_rate /
   commander_rate`` steps tick every commander (failsafes, landing);
2. check every pair of vehicles for contact (closer than 2 x ``[safety]
   vehicle_radius_m``, :mod:`sim_plant.contact`): a contact is a WARNING in the log, counted
   in ``stats['contacts']`` and, with ``--truth``, an Event on ``events/plant``;
3. send every telemetry message the :class:`StreamScheduler` says is due; with ``--truth``,
   publish ground truth (``truth_rate_hz``) and, every ``STATS_PERIOD_S`` and once more on
   the way out, the plant's statistics (:meth:`PlantServer.statistics` on ``plant/stats``:
   what ``goalswap up`` judges a run by);
4. wait on all sockets until the next physics step or telemetry deadline, and hand each
   arriving datagram to its vehicle's endpoint.

If the loop falls behind by more than ``max_catchup_steps`` it skips physics time (counted
in ``stats['overruns']``) rather than spiralling. The plant clock ``now_s`` is
``time.monotonic()`` minus the start, read only here; everything below gets it passed in.
"""

from __future__ import annotations

import logging
import selectors
import threading
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from gscommon.plant_stats import PlantStats
from gscommon.scenario import Scenario
from gscommon.truth import TruthSample
from gscommon.wire import WireError, encode
from sim_plant.commander import Commander, CommanderConfig
from sim_plant.contact import Contact, ContactDetector, contact_event
from sim_plant.control import PositionGains, position_control
from sim_plant.dynamics import QuadrotorParams
from sim_plant.endpoint import VehicleEndpoint
from sim_plant.errors import PlantConfigError
from sim_plant.link import Link
from sim_plant.ports import PortConfig, check_port_layout, parse_vehicle_ids
from sim_plant.setpoints import Limits
from sim_plant.telemetry import DEFAULT_RATES_HZ, StreamScheduler
from sim_plant.truth import TruthPublisher
from sim_plant.world import World

__all__ = ["PlantOptions", "PlantServer", "PortConfig", "hosted_vehicle_ids", "initial_positions",
           "parse_vehicle_ids", "physics_dt_s"]

log = logging.getLogger(__name__)

_STEPS_PER_PASS = 5
STATS_PERIOD_S = 1.0  # plant/stats publication period


@dataclass(frozen=True)
class PlantOptions:
    """Everything the command line can set. ``vehicle_ids`` are 1-based (None = all)."""

    ports: PortConfig = field(default_factory=PortConfig)
    vehicle_ids: tuple[int, ...] | None = None
    physics_rate_hz: float | None = None  # None: 1 / scenario.plant.physics_dt_s
    commander_rate_hz: float = 50.0
    control_rate_hz: float = 250.0  # position controller; u is held between updates
    hover_altitude_m: float = 0.0  # altitude of 2-D (planar) vehicles
    signing_keys: Mapping[int, bytes] = field(default_factory=dict)  # vehicle id -> key
    gains: PositionGains = field(default_factory=PositionGains)
    commander: CommanderConfig = field(default_factory=CommanderConfig)
    rates_hz: Mapping[str, Mapping[int, float]] = field(
        default_factory=lambda: DEFAULT_RATES_HZ)
    gcs_link: bool = True
    seed: int | None = None
    max_catchup_steps: int = 200
    truth_swarm: str | None = None  # publish ground truth on zenoh under gs/<swarm>/truth/
    truth_connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    truth_rate_hz: float = 20.0
    # more zenoh configuration for the truth session: the security profile's (key, JSON5)
    # pairs (TLS, the plant role's credentials; gscommon/secure.py)
    truth_zenoh: tuple[tuple[str, str], ...] = ()


def hosted_vehicle_ids(scenario: Scenario, requested: tuple[int, ...] | None) -> tuple[int, ...]:
    """The 1-based ids of the vehicles to host: ``requested`` (``--vehicles``), validated
    against the scenario, or all of them."""
    n_all = scenario.n_agents
    ids = requested or tuple(range(1, n_all + 1))
    bad = [i for i in ids if not 1 <= i <= n_all]
    if bad:
        raise PlantConfigError(f"--vehicles: id {bad[0]} is not in 1..{n_all} "
                               f"(scenario {scenario.name!r} has {n_all} vehicles)")
    if len(set(ids)) != len(ids):
        raise PlantConfigError("--vehicles: an id is listed twice")
    return tuple(ids)


def physics_dt_s(scenario: Scenario, rate_hz: float | None) -> float:
    """The physics step [s]: 1 / ``rate_hz`` (``--rate-hz``), or the scenario's
    ``[plant] physics_dt_s``."""
    rate = rate_hz or 1.0 / scenario.plant.physics_dt_s
    if not rate > 0:
        raise PlantConfigError(f"--rate-hz: expected a positive rate, found {rate}")
    return 1.0 / rate


def initial_positions(scenario: Scenario, vehicle_ids: tuple[int, ...],
                      seed: int | None) -> np.ndarray:
    """(n, 3) [m] paper frame: where the hosted vehicles start (at rest, see docs/plant.md);
    z = 0 for a planar scenario (the world puts them at the hover altitude)."""
    p0, _v0 = scenario.initial_state(seed)
    pos0 = np.zeros((len(vehicle_ids), 3))
    pos0[:, : scenario.dim] = p0[[i - 1 for i in vehicle_ids]]
    return pos0


def _quadrotor_params(scenario: Scenario) -> QuadrotorParams:
    try:
        return QuadrotorParams.from_mapping(scenario.plant.quadrotor)
    except ValueError as exc:
        raise PlantConfigError(f"{scenario.source}: [plant.quadrotor] {exc}") from None


@dataclass
class _Loop:
    """The state of :meth:`PlantServer.run` between passes."""

    u: np.ndarray  # (n, 3) [m/s^2] the position controller's output, held between updates
    tick_every: int  # physics steps per commander tick
    ctrl_every: int  # physics steps per position-controller update
    next_stats_s: float
    steps: int = 0  # physics steps run
    lag_s: float = 0.0  # physics time skipped so far
    next_truth_s: float = 0.0


class PlantServer:
    """Hosts the scenario's vehicles; :meth:`run` blocks, :meth:`start` runs a thread."""

    def __init__(self, scenario: Scenario, options: PlantOptions | None = None) -> None:
        opts = options or PlantOptions()
        self.scenario = scenario
        self.options = opts
        self.vehicle_ids = hosted_vehicle_ids(scenario, opts.vehicle_ids)
        self.dt_s = physics_dt_s(scenario, opts.physics_rate_hz)
        params = _quadrotor_params(scenario)
        pos0 = initial_positions(scenario, self.vehicle_ids, opts.seed)
        self.world = World(scenario.plant.model, pos0, params, planar=scenario.dim == 2,
                           hover_altitude_m=opts.hover_altitude_m)
        self.limits = Limits(max_accel_m_s2=scenario.plant.max_accel_m_s2)
        self.scheduler = StreamScheduler()
        self.counters: dict[int, Counter[str]] = {}
        self.endpoints: list[VehicleEndpoint] = []
        self.stats: Counter[str] = Counter()
        self._links: list[tuple[Link, VehicleEndpoint]] = []
        self._bound: list[Link] = []
        self.truth: TruthPublisher | None = None
        self.contacts = ContactDetector(self.vehicle_ids, scenario.safety.vehicle_radius_m)
        n = len(self.vehicle_ids)
        self._pos_sp = np.full((n, 3), np.nan)
        self._vel_sp = np.full((n, 3), np.nan)
        self._acc_sp = np.full((n, 3), np.nan)
        self._synced: list[object] = [None] * n
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._start_mono = time.monotonic()
        check_port_layout(opts.ports, self.vehicle_ids, opts.gcs_link)
        try:
            for row, vid in enumerate(self.vehicle_ids):
                self._add_vehicle(row, vid)
        except BaseException:
            self.close()
            raise
        if opts.truth_swarm:
            self._open_truth(opts.truth_swarm)
        log.info("plant: %d %s vehicle(s) %s, physics %.0f Hz, offboard ports %s:%d+i",
                 n, scenario.plant.model, list(self.vehicle_ids), 1.0 / self.dt_s,
                 opts.ports.host, opts.ports.offboard_local)

    def _add_vehicle(self, row: int, vid: int) -> None:
        """Bind vehicle ``vid``'s links (offboard, and GCS unless disabled) on the ports of its
        instance ``vid - 1`` and give it a commander homed where it starts."""
        opts, ports = self.options, self.options.ports
        inst = vid - 1
        counters: Counter[str] = Counter()
        self.counters[vid] = counters
        key = opts.signing_keys.get(vid)
        links = {"offboard": self._bind(Link("offboard", vid, ports.host,
                                             ports.offboard_local + inst,
                                             ports.offboard_remote + inst, counters, key))}
        if opts.gcs_link:
            links["gcs"] = self._bind(Link("gcs", vid, ports.host, ports.gcs_local + inst,
                                           ports.gcs_remote, counters, key))
        pos = self.world.state.pos[row]
        home = (float(pos[0]), float(pos[1]), float(pos[2]))
        cmdr = Commander.create(replace(opts.commander, planar=self.scenario.dim == 2), home)
        ep = VehicleEndpoint(row, vid, self.world, cmdr, self.scheduler, self.limits, links,
                             counters, boot_s=0.0)
        self.endpoints.append(ep)
        for kind, link in links.items():
            self.scheduler.add_link(row, kind, opts.rates_hz.get(kind, {}), 0.0,
                                    phase=row / len(self.vehicle_ids))
            self._links.append((link, ep))
        self._sync(row)

    def _open_truth(self, swarm: str) -> None:
        """The zenoh publisher of truth, events and statistics; optional, never fatal."""
        try:
            self.truth = TruthPublisher(swarm, self.vehicle_ids, self.options.truth_connect,
                                        inserts=self.options.truth_zenoh)
        except Exception as exc:  # noqa: BLE001 - truth is optional, never fatal
            log.warning("ground truth on zenoh disabled: %s", exc)

    # ------------------------------------------------------------------ public API

    def now_s(self) -> float:
        return time.monotonic() - self._start_mono

    def endpoint(self, vehicle_id: int) -> VehicleEndpoint:
        return self.endpoints[self.vehicle_ids.index(vehicle_id)]

    def start(self) -> PlantServer:
        """Run :meth:`run` in a daemon thread (tests, embedding)."""
        self._thread = threading.Thread(target=self.run, name="sim_plant", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        self.close()

    def request_stop(self) -> None:
        """Ask :meth:`run` to return (safe from a signal handler)."""
        self._stop.set()

    def close(self) -> None:
        """Close every socket and the zenoh session (idempotent)."""
        for link in self._bound:
            link.close()
        if self.truth is not None:
            truth, self.truth = self.truth, None
            try:
                truth.close()
            except Exception as exc:  # noqa: BLE001 - shutting down anyway
                log.warning("closing zenoh: %s", exc)

    def truth_samples(self, now_s: float) -> list[TruthSample]:
        """Ground truth of every hosted vehicle (paper frame)."""
        st = self.world.state
        att, _ = self.world.attitude()
        out = []
        for ep in self.endpoints:
            i = ep.index
            p, v, a = st.pos[i].tolist(), st.vel[i].tolist(), att[i].tolist()
            out.append(TruthSample(ep.sysid, now_s, (p[0], p[1], p[2]), (v[0], v[1], v[2]),
                                   (a[0], a[1], a[2]), ep.commander.armed,
                                   ep.commander.mode.label))
        return out

    def statistics(self, wall_s: float) -> PlantStats:
        """The loop's counters after ``wall_s`` of wall time: real-time factor = simulated
        time (steps run x dt) / wall time, over the plant's life (start-up included)."""
        st, dt = self.stats, self.dt_s
        return PlantStats(wall_s, st["steps"], st["steps"] * dt / max(wall_s, 1e-9),
                          st["overruns"], st["skipped_steps"] * dt, st["contacts"])

    def _publish_stats(self, stats: PlantStats) -> None:
        if self.truth is None:
            return
        try:
            self.truth.publish_stats(stats)
        except Exception as exc:  # noqa: BLE001 - statistics must not stop the plant
            log.warning("plant statistics on zenoh not published: %s", exc)

    def _bind(self, link: Link) -> Link:
        self._bound.append(link)
        return link

    def __enter__(self) -> PlantServer:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ loop

    def run(self) -> None:
        """Serve until :meth:`request_stop` (sockets stay open; :meth:`close` them)."""
        sel = selectors.DefaultSelector()
        for link, ep in self._links:
            sel.register(link.sock, selectors.EVENT_READ, (link, ep))
        rate_hz = 1.0 / self.dt_s
        lp = _Loop(u=np.zeros((self.world.n, 3)),
                   tick_every=max(1, round(rate_hz / self.options.commander_rate_hz)),
                   ctrl_every=max(1, round(rate_hz / self.options.control_rate_hz)),
                   next_stats_s=STATS_PERIOD_S)
        try:
            while not self._stop.is_set():
                now = self.now_s()
                if self._physics_pass(lp, now) > 0:
                    for c in self.contacts.update(self.world.state.pos, now):
                        self._on_contact(c)
                self._publish_due(lp, now)
                for row, kind, msg_id in self.scheduler.pop_due(now):
                    ep = self.endpoints[row]
                    ep.now_s = now
                    ep.send(ep.links[kind], msg_id)
                next_t = min(lp.lag_s + (lp.steps + 1) * self.dt_s, self.scheduler.next_due_s())
                self._serve(sel, max(0.0, next_t - self.now_s()))
        finally:
            sel.close()
            self.stats["steps"] = lp.steps
            end = self.statistics(self.now_s())
            self._publish_stats(end)
            log.info("plant: %d physics steps in %.1f s of wall time (real-time factor %.3f), "
                     "%d overruns, %.3f s skipped, %d contacts", end.steps, end.wall_s,
                     end.real_time_factor, end.overruns, end.skipped_s, end.contacts)

    def _physics_pass(self, lp: _Loop, now: float) -> int:
        """Run the physics steps due at ``now`` (at most _STEPS_PER_PASS, after skipping
        what is beyond ``max_catchup_steps``); how many ran."""
        dt = self.dt_s
        due = self._catch_up(lp, int((now - lp.lag_s) / dt) - lp.steps)
        # at most _STEPS_PER_PASS steps before telemetry and sockets get a turn,
        # so a slow pass does not starve them (the remaining steps run next pass)
        ran = min(due, _STEPS_PER_PASS)
        world, gains, amax = self.world, self.options.gains, self.limits.max_accel_m_s2
        for _ in range(ran):
            if lp.steps % lp.ctrl_every == 0:
                st = world.state
                lp.u = position_control(st.pos, st.vel, self._pos_sp, self._vel_sp,
                                        self._acc_sp, gains, amax)
            world.step(lp.u, dt)
            lp.steps += 1
            if lp.steps % lp.tick_every == 0:
                self._tick_all(now)
        self.stats["steps"] = lp.steps
        self.stats["passes"] += 1
        return ran

    def _catch_up(self, lp: _Loop, due: int) -> int:
        """``due`` steps, or at most ``max_catchup_steps`` of them: the rest is skipped
        physics time (counted, and logged at 1, 10, 100 and every 1000 overruns)."""
        limit = self.options.max_catchup_steps
        if due <= limit:
            return due
        skip = due - limit
        lp.lag_s += skip * self.dt_s
        self.stats["overruns"] += 1
        self.stats["skipped_steps"] += skip
        n = self.stats["overruns"]
        if n in (1, 10, 100) or n % 1000 == 0:
            log.warning("plant: physics fell behind the wall clock (%d times, %.3f s of "
                        "simulated time skipped so far): the machine is overloaded, vehicles "
                        "lag the mission clock", n, self.stats["skipped_steps"] * self.dt_s)
        return limit

    def _publish_due(self, lp: _Loop, now: float) -> None:
        """Ground truth at ``truth_rate_hz`` and statistics every STATS_PERIOD_S."""
        if self.truth is not None and now >= lp.next_truth_s:
            lp.next_truth_s = max(lp.next_truth_s + 1.0 / self.options.truth_rate_hz, now)
            try:
                self.truth.publish(self.truth_samples(now))
            except Exception as exc:  # noqa: BLE001 - truth must not stop the plant
                log.warning("ground truth on zenoh stopped: %s", exc)
                self.truth = None
        if now >= lp.next_stats_s:
            lp.next_stats_s = max(lp.next_stats_s + STATS_PERIOD_S, now)
            self._publish_stats(self.statistics(now))

    def _serve(self, sel: selectors.BaseSelector, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for datagrams and hand each to its vehicle."""
        for key, _mask in sel.select(timeout_s):
            link, ep = key.data
            t = self.now_s()
            ep.now_s = t
            link.receive(t, ep.handle)
            self._sync(ep.index)

    def _on_contact(self, c: Contact) -> None:
        """Log, count and (with --truth) publish a contact starting or ending."""
        a, b = c.vehicles
        if c.phase == "start":
            self.stats["contacts"] += 1
            log.warning("plant: CONTACT: vehicles %d and %d are %.3f m apart (closer than "
                        "2 x vehicle_radius_m = %.3f m) at plant t = %.2f s", a, b,
                        c.distance_m, self.contacts.contact_m, c.t_s)
        else:
            log.info("plant: contact of vehicles %d and %d ended at plant t = %.2f s after "
                     "%.2f s (closest %.3f m)", a, b, c.t_s, c.duration_s, c.min_distance_m)
        if self.truth is None:
            return
        try:
            self.truth.publish_event(encode(contact_event(c, time.time_ns() // 1000)))
        except WireError as exc:
            log.warning("plant: contact event not encodable: %s", exc)
        except Exception as exc:  # noqa: BLE001 - an event must not stop the plant
            log.warning("plant: contact event not published on zenoh: %s", exc)

    def _tick_all(self, now: float) -> None:
        on_ground = self.world.on_ground()
        for ep in self.endpoints:
            ep.now_s = now
            ep.tick(on_ground)
            self._sync(ep.index)

    def _sync(self, row: int) -> None:
        """Copy a commander's target and arming into the vectorised arrays."""
        cmdr = self.endpoints[row].commander
        self.world.armed[row] = cmdr.armed
        tgt = cmdr.target
        if self._synced[row] is tgt:
            return
        self._synced[row] = tgt
        self._pos_sp[row] = tgt.pos
        self._vel_sp[row] = tgt.vel
        self._acc_sp[row] = tgt.acc
