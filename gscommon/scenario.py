"""Scenario files: the one description of a formation experiment, validated once at load.

A scenario is TOML. Slots and agents are numbered 1..N in files and in everything a user
sees (the paper's numbering); arrays inside the code use index = id - 1. Agent i starts in
slot i. See ``docs/scenario-format.md`` for every key; ``load_scenario`` rejects unknown
keys, wrong shapes, negative gains and control graphs without a spanning tree rooted at the
leader (Assumption 4) with a :class:`ScenarioError` naming file, key and what was expected.

This module lives in ``gscommon`` because both the agent (control, slots, graph) and the
plant (initial states, vehicle model) read scenarios, and they must not import each other.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gscommon.errors import GoalswapError
from gscommon.scenario_checks import leader_problem
from gscommon.validate import (
    CONTROL_RATE_HZ,
    MAX_AGENTS,
    MAX_DURATION_S,
    MAX_GAIN,
    PHYSICS_RATE_HZ,
    in_range,
    interval,
)

__all__ = [
    "CRITERIA",
    "GEOMETRIC_DEFAULTS",
    "SCHEDULES",
    "DEFAULT_MIN_GAIN",
    "DEFAULT_POLICY",
    "POLICIES",
    "POLICY_DEFAULTS",
    "AssignmentConfig",
    "ControlConfig",
    "InitialConfig",
    "LeaderConfig",
    "QUADROTOR_MAX",
    "QUADROTOR_ZERO_ALLOWED",
    "policy_settings",
    "PlantConfig",
    "Scenario",
    "SafetyConfig",
    "ScenarioError",
    "decode_utf8",
    "load_scenario",
    "parse_scenario",
    "smallest_graph_eigenvalue",
]


MAX_RANGE_M = 1e5  # R: the range cells are (1 + eta) R wide; beyond this it is a typo

# ``[plant.quadrotor]``: every field of sim_plant.dynamics.QuadrotorParams (a test keeps the
# two in step; gscommon cannot import sim_plant) -> its largest value. All are positive
# (masses, inertias, lengths, gains, the attitude filter's bandwidth) but boundary_layer,
# whose 0 selects sign(); the tilt stays below 1.5 rad (the safety filter's tan()).
QUADROTOR_MAX: dict[str, float] = {
    "g": 100.0, "mass": 1e4, "ixx": 1e4, "iyy": 1e4, "izz": 1e4, "arm": 100.0,
    "k_smc": MAX_GAIN, "lambda_smc": MAX_GAIN, "boundary_layer": 100.0, "max_tilt_rad": 1.5,
    "ref_omega": MAX_GAIN,
}
QUADROTOR_ZERO_ALLOWED = frozenset({"boundary_layer"})


class ScenarioError(GoalswapError):
    """A scenario file that does not validate. ``str()`` names file, key and expectation."""

    def __init__(self, source: str, key: str, message: str) -> None:
        self.source = source
        self.key = key
        self.message = message
        super().__init__(f"{source}: [{key}] {message}")


@dataclass(frozen=True)
class LeaderConfig:
    """Per-axis leader trajectory p0_k(t) = offset_k + rate_k t + amp_k sin(omega_k t + phase_k).

    Covers Example 1 (x = 0.2 t, y = 0.2 sin(t/2)) and Example 2 (10 sin(t/2), 10 cos(t/2),
    t + 30) with exact derivatives (Assumption 1). Arrays have shape (d,).
    """

    offset: np.ndarray
    rate: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray


@dataclass(frozen=True)
class ControlConfig:
    """Gains of eqs. (2), (6), (7). Scalars apply to every agent."""

    k1: float
    k2: float
    gamma: tuple[float, float, float]
    rate_hz: float  # the field runtime's control rate
    estimator_init: str  # "zero": p_hat = v_hat = u_hat = 0; "leader": the leader's t = 0 state


CRITERIA = ("paper", "cost_to_go")  # Algorithm 1's swap criteria (agent/core/assignment.py)
# ``[assignment] schedule``: how the instants are spaced (agent/core/assignment.py
# InstantSchedule): "even" every period_s (the paper's); "geometric" gaps period_s growth^k
# up to period_max_s (dense while the errors are large, sparse later)
SCHEDULES = ("even", "geometric")
GEOMETRIC_DEFAULTS = (1.5, 0.5)  # growth, period_max_s [s] (docs/paper-notes.md, measured)
# ``[assignment] policy`` (docs/scenario-format.md): "paper" = Algorithm 1 as published, one
# pairwise exchange per instant from t_1 on; "auction" = a distributed auction to
# convergence at mission start, then online pairwise exchanges (agent/core/auction.py)
POLICIES = ("paper", "auction")
DEFAULT_POLICY = "auction"
# what a scenario that leaves them out gets, per policy: criterion, period_s and
# max_swaps_per_instant (None: max(1, N // 2), every disjoint pair)
POLICY_DEFAULTS: dict[str, tuple[str, float, int | None]] = {
    "paper": ("paper", 0.05, 1),
    "auction": ("cost_to_go", 0.05, None),
}
# ``[assignment] min_gain``: an exchange must lower the pair's criterion by more than this
# fraction of e_cur (docs/swap-protocol.md "Minimum gain": the measurement behind it)
DEFAULT_MIN_GAIN = 0.015
MAX_MIN_GAIN = 0.9  # e_new >= 0, so a gain is at most e_cur; 1 would forbid every exchange
# ``[assignment] max_cycle_len``: the longest exchange the online part commits (2: pairs only,
# the paper's; 3..MAX_CYCLE_LEN: k-party cycles through the swap protocol where no pair
# improves, docs/swap-protocol.md "k-party cycles"). Per policy: the paper keeps pairs.
CYCLE_LEN_DEFAULTS = {"paper": 2, "auction": 5}
MAX_CYCLE_LEN = 8  # agent/core/swap_messages.py MAX_CYCLE_LEN: what one PREPARE may carry


def cycle_len_of(a: AssignmentConfig, policy: str) -> int:
    """``max_cycle_len`` a run of ``policy`` uses: the scenario's own when ``policy`` is the
    scenario's, else that policy's default (CYCLE_LEN_DEFAULTS)."""
    if policy not in POLICIES:
        raise ValueError(f"unknown assignment policy {policy!r}; expected one of "
                         f"{', '.join(POLICIES)}")
    return a.max_cycle_len if policy == a.policy else CYCLE_LEN_DEFAULTS[policy]


def policy_settings(a: AssignmentConfig, n: int, policy: str) -> tuple[str, int]:
    """(criterion, max_swaps_per_instant) a run of ``policy`` uses: the scenario's own when
    ``policy`` is the scenario's, else that policy's defaults (POLICY_DEFAULTS) -- what
    ``goalswap sim --compare`` runs for the other policies."""
    if policy not in POLICIES:
        raise ValueError(f"unknown assignment policy {policy!r}; expected one of "
                         f"{', '.join(POLICIES)}")
    if policy == a.policy:
        return a.criterion, a.max_swaps_per_instant
    crit, _, swaps = POLICY_DEFAULTS[policy]
    return crit, max(1, n // 2) if swaps is None else swaps


@dataclass(frozen=True)
class AssignmentConfig:
    """Algorithm 1 parameters. ``period_s`` is the spacing of the instants t_k; ``policy``
    one of POLICIES."""

    enabled: bool
    period_s: float
    start_s: float
    criterion: str  # one of CRITERIA
    comm_range_m: float
    max_swaps_per_instant: int
    min_gain: float = DEFAULT_MIN_GAIN  # relative: e_cur - e_new > min_gain e_cur
    policy: str = "paper"
    max_cycle_len: int = 2  # longest online exchange (2: pairs only; CYCLE_LEN_DEFAULTS)
    schedule: str = "even"  # one of SCHEDULES; "geometric": period_s is the first gap
    growth: float = 1.0  # geometric: each gap this many times the one before
    period_max_s: float = math.inf  # geometric: no gap longer than this


@dataclass(frozen=True)
class InitialConfig:
    """Initial follower states: explicit arrays, or a seeded uniform box."""

    positions: np.ndarray | None  # (n, d) [m]
    velocities: np.ndarray | None  # (n, d) [m/s]
    position_low: np.ndarray | None  # (d,)
    position_high: np.ndarray | None
    velocity_low: np.ndarray | None
    velocity_high: np.ndarray | None


@dataclass(frozen=True)
class PlantConfig:
    """Vehicle model: 'double_integrator' (eq. 1) or 'quadrotor' (eq. 18 + attitude SMC)."""

    model: str
    physics_dt_s: float
    max_accel_m_s2: float
    quadrotor: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class SafetyConfig:
    """The collision-avoidance filter every follower runs its eq. (7) command through
    (agent/core/safety.py, docs/safety.md). Distances [m], accelerations [m/s^2]."""

    enabled: bool
    min_separation_m: float  # no two vehicles closer than this (centre to centre)
    vehicle_radius_m: float  # contact = two vehicles closer than 2 x this
    max_brake_m_s2: float  # the braking acceleration the barrier may count on (alpha)
    barrier_gain_per_s: float  # class-K gain of the barrier condition dh/dt >= -gain h
    margin_m: float  # added to min_separation_m: sample age and the plant's tracking lag
    response_lag_s: float  # the plant's acceleration tracking lag used in the margin
    lateral_limit_m_s2: float = math.inf  # the most a constraint may demand (derived)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. ``goals``: (n, d) [m] relative to the leader, slot k at row k-1."""

    name: str
    source: str
    description: str
    dim: int
    seed: int
    duration_s: float
    goals: np.ndarray
    edges: tuple[tuple[int, int], ...]  # slot ids (1-based), undirected
    leader_linked: tuple[int, ...]  # slot ids (1-based)
    leader: LeaderConfig
    control: ControlConfig
    assignment: AssignmentConfig
    initial: InitialConfig
    plant: PlantConfig
    snapshot_t_s: float
    safety: SafetyConfig
    raw: Mapping[str, Any] = field(repr=False, default_factory=dict)

    @property
    def n_agents(self) -> int:
        return int(self.goals.shape[0])

    def slot_adjacency(self) -> np.ndarray:
        """(n, n) 0/1 adjacency between slot indices (0-based), symmetric."""
        a = np.zeros((self.n_agents, self.n_agents), dtype=np.int8)
        for i, j in self.edges:
            a[i - 1, j - 1] = a[j - 1, i - 1] = 1
        return a

    def leader_mask(self) -> np.ndarray:
        """(n,) bool: slot index k is leader-linked (b = 1)."""
        b = np.zeros(self.n_agents, dtype=bool)
        for k in self.leader_linked:
            b[k - 1] = True
        return b

    def initial_state(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Initial (positions (n, d) [m], velocities (n, d) [m/s]) for ``seed``.

        Explicit arrays win; otherwise a uniform draw in the configured box from
        ``numpy.random.default_rng(seed)`` (the scenario's seed when ``seed`` is None), in
        which no two vehicles start in contact (closer than 2 x ``vehicle_radius_m``): a
        position that would is drawn again, from a second stream, so a draw without contact
        is the plain uniform one and the velocities are the same either way. A box that
        cannot hold them raises :class:`ScenarioError`.
        """
        ini = self.initial
        s = self.seed if seed is None else seed
        rng = np.random.default_rng(s)
        n, d = self.n_agents, self.dim
        if ini.positions is not None:
            p = ini.positions.copy()
        else:
            assert ini.position_low is not None and ini.position_high is not None
            p = rng.uniform(ini.position_low, ini.position_high, size=(n, d))
            self._apart(p, np.random.default_rng([s, 1]))
        if ini.velocities is not None:
            v = ini.velocities.copy()
        elif ini.velocity_low is not None and ini.velocity_high is not None:
            v = rng.uniform(ini.velocity_low, ini.velocity_high, size=(n, d))
        else:
            v = np.zeros((n, d))
        return p, v

    # draws per vehicle before the box is called too small for the vehicles
    APART_TRIES = 2000

    def _apart(self, p: np.ndarray, rng: np.random.Generator) -> None:
        """Redraw, in place, each position closer than 2 x vehicle_radius_m to an earlier
        one (initial_state)."""
        ini = self.initial
        lo, hi = ini.position_low, ini.position_high
        assert lo is not None and hi is not None
        dmin2 = (2.0 * self.safety.vehicle_radius_m) ** 2
        for i in range(1, p.shape[0]):
            tries = 0
            while np.min(np.sum((p[:i] - p[i]) ** 2, axis=1)) < dmin2:
                tries += 1
                if tries > self.APART_TRIES:
                    raise ScenarioError(
                        self.source, "initial.position_low",
                        f"the box {lo.tolist()} .. {hi.tolist()} cannot hold {p.shape[0]} "
                        f"vehicles {2.0 * self.safety.vehicle_radius_m:g} m apart "
                        "(2 x safety.vehicle_radius_m, so they do not start in contact): "
                        "widen it or give [initial] positions")
                p[i] = rng.uniform(lo, hi)


# --------------------------------------------------------------------------- validation


class _Reader:
    """Typed access to one TOML table that records which keys were consumed."""

    def __init__(self, source: str, table: Mapping[str, Any], prefix: str) -> None:
        self.source = source
        self.table = table
        self.prefix = prefix
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def err(self, name: str, message: str) -> ScenarioError:
        return ScenarioError(self.source, self.key(name), message)

    def has(self, name: str) -> bool:
        return name in self.table

    def get(self, name: str, default: Any = ..., *, required: bool = False) -> Any:
        self.used.add(name)
        if name not in self.table:
            if required or default is ...:
                near = difflib.get_close_matches(name, [str(k) for k in self.table], 1, 0.5)
                hint = f" (this table has {self.key(near[0])!r}: a typo?)" if near else ""
                raise self.err(name, "is required but missing" + hint)
            return default
        return self.table[name]

    def number(self, name: str, default: Any = ..., *, positive: bool = False,
               nonneg: bool = False, minimum: float | None = None,
               maximum: float | None = None) -> float:
        """A finite float; ``positive`` (> 0) or ``nonneg`` (>= 0) or ``minimum``, and at
        most ``maximum``: out of range is an error naming the key and the range."""
        val = self.get(name, default)
        if isinstance(val, bool) or not isinstance(val, int | float):
            raise self.err(name, f"expected a number, found {type(val).__name__} {val!r}")
        fval = float(val)
        if not math.isfinite(fval):
            raise self.err(name, f"expected a finite number, found {val!r}")
        if positive and fval <= 0:
            raise self.err(name, f"expected a positive number, found {val!r}")
        if nonneg and fval < 0:
            raise self.err(name, f"expected a number >= 0, found {val!r}")
        if minimum is not None or maximum is not None:
            lo = minimum if minimum is not None else 0.0 if positive or nonneg else -math.inf
            hi = maximum if maximum is not None else math.inf
            lo_open = positive and minimum is None
            if not in_range(fval, lo, hi, lo_open):
                raise self.err(name, f"expected a number in {interval(lo, hi, lo_open)}, "
                                     f"found {val!r}")
        return fval

    def integer(self, name: str, default: Any = ..., *, minimum: int | None = None,
                maximum: int | None = None) -> int:
        val = self.get(name, default)
        if isinstance(val, bool) or not isinstance(val, int):
            raise self.err(name, f"expected an integer, found {val!r}")
        if maximum is not None and not (minimum or 0) <= val <= maximum:
            raise self.err(name, f"expected an integer in {minimum or 0}..{maximum}, "
                                 f"found {val}")
        if minimum is not None and val < minimum:
            raise self.err(name, f"expected an integer >= {minimum}, found {val}")
        return int(val)

    def string(self, name: str, default: Any = ..., *, choices: Sequence[str] = ()) -> str:
        val = self.get(name, default)
        if not isinstance(val, str):
            raise self.err(name, f"expected a string, found {val!r}")
        if choices and val not in choices:
            raise self.err(name, f"expected one of {', '.join(choices)}; found {val!r}")
        return val

    def boolean(self, name: str, default: Any = ...) -> bool:
        val = self.get(name, default)
        if not isinstance(val, bool):
            raise self.err(name, f"expected true or false, found {val!r}")
        return val

    def array(self, name: str, shape: tuple[int | None, ...], default: Any = ...) -> np.ndarray:
        val = self.get(name, default)
        if val is None:
            return None  # type: ignore[return-value]
        try:
            arr = np.asarray(val, dtype=float)
        except (TypeError, ValueError):
            raise self.err(name, f"expected numbers with shape {_fmt_shape(shape)}, "
                                 f"found {val!r}") from None
        if arr.ndim != len(shape) or any(s is not None and s != a
                                          for s, a in zip(shape, arr.shape, strict=True)):
            raise self.err(name, f"expected shape {_fmt_shape(shape)}, found {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise self.err(name, "expected finite numbers, found NaN or inf")
        return arr

    def table_reader(self, name: str, *, required: bool = False) -> _Reader:
        val = self.get(name, None if not required else ...)
        if val is None:
            val = {}
        if not isinstance(val, Mapping):
            raise self.err(name, f"expected a table, found {type(val).__name__}")
        return _Reader(self.source, val, self.key(name))

    def finish(self) -> None:
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            raise self.err(unknown[0], f"unknown key (known here: {', '.join(sorted(self.used))})")


def _fmt_shape(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file; raise :class:`ScenarioError` on any problem."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ScenarioError(str(p), "-", f"cannot read file: {exc.strerror or exc}") from None
    return parse_scenario(decode_utf8(data, str(p)), source=str(p))


def decode_utf8(data: bytes, source: str) -> str:
    """``data`` decoded as UTF-8 (a leading byte-order mark dropped), or a
    :class:`ScenarioError` naming the byte offset and line of the first bad byte."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ScenarioError(source, "-", f"not UTF-8 text: byte 0x{data[exc.start]:02x} at "
                                         f"offset {exc.start} (line {line}); TOML files are "
                                         "UTF-8") from None


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate scenario TOML ``text``; ``source`` names it in every error.

    Tables are read in file order of the format (top-level keys, slots, graph, leader,
    control, assignment, initial, plant, safety, figures), so the first problem found is
    the one reported."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "-", f"not valid TOML: {exc}") from None
    r = _Reader(source, data, "")
    name = r.string("name")
    description = r.string("description", "")
    dim = r.integer("dim")
    if dim not in (2, 3):
        raise r.err("dim", f"expected 2 or 3, found {dim}")
    seed = r.integer("seed", 0, minimum=0)
    duration_s = r.number("duration_s", positive=True, maximum=MAX_DURATION_S)

    goals = _parse_goals(r.table_reader("slots", required=True), dim)
    n = goals.shape[0]
    edges, linked = _parse_graph(r.table_reader("graph", required=True), n)
    leader = _parse_leader(r.table_reader("leader", required=True), dim)
    control = _parse_control(r.table_reader("control", required=True))
    _check_estimator_stable(source, n, edges, linked, control)
    assignment = _parse_assignment(r.table_reader("assignment", required=True), n)
    initial = _parse_initial(r.table_reader("initial", required=True), n, dim)
    plant = _parse_plant(r.table_reader("plant"), dim)
    safety = _parse_safety(r.table_reader("safety"), plant, goals)
    limit = (safety.lateral_limit_m_s2 if math.isfinite(safety.lateral_limit_m_s2)
             else plant.max_accel_m_s2)
    if (problem := leader_problem(leader, plant, limit, initial, duration_s)) is not None:
        raise ScenarioError(source, *problem)  # a leader no vehicle can follow
    ft = r.table_reader("figures")
    snapshot_t_s = ft.number("snapshot_t_s", min(1.0, duration_s), nonneg=True,
                             maximum=MAX_DURATION_S)
    ft.finish()
    r.finish()

    return Scenario(name=name, source=source, description=description, dim=dim, seed=seed,
                    duration_s=duration_s, goals=goals, edges=tuple(edges),
                    leader_linked=tuple(linked), leader=leader, control=control,
                    assignment=assignment, initial=initial, plant=plant,
                    snapshot_t_s=snapshot_t_s, safety=safety, raw=data)


def _parse_goals(slots: _Reader, dim: int) -> np.ndarray:
    """``[slots]``: the goals, (n, d) [m] relative to the leader, at least one."""
    goals = slots.array("goals", (None, dim))
    if not 1 <= goals.shape[0] <= MAX_AGENTS:
        raise slots.err("goals", f"expected 1..{MAX_AGENTS} slots, found {goals.shape[0]}")
    slots.finish()
    return goals


def _parse_graph(graph: _Reader, n: int) -> tuple[list[tuple[int, int]], list[int]]:
    """``[graph]``: (edges, leader-linked slots), 1-based; every slot must reach the leader
    (Assumption 4)."""
    edges = _parse_edges(graph, graph.get("edges"), n)
    linked_raw = graph.get("leader_linked")
    if not isinstance(linked_raw, list) or not linked_raw:
        raise graph.err("leader_linked", "expected a non-empty list of slot ids 1..N")
    linked: list[int] = []
    for k in linked_raw:
        if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= n:
            raise graph.err("leader_linked", f"expected slot ids in 1..{n}, found {k!r}")
        if k not in linked:
            linked.append(k)
    graph.finish()
    unreached = _unreached_from_leader(n, edges, linked)
    if unreached:
        raise ScenarioError(graph.source, "graph", "control graph has no spanning tree rooted "
                            "at the leader (Assumption 4): slots " +
                            ", ".join(map(str, unreached)) + " are not reachable")
    return edges, linked


def _parse_leader(lt: _Reader, dim: int) -> LeaderConfig:
    """``[leader]``: the per-axis trajectory terms, each (d,), absent = zeros."""
    zeros = [0.0] * dim
    leader = LeaderConfig(
        offset=lt.array("offset", (dim,), zeros), rate=lt.array("rate", (dim,), zeros),
        amplitude=lt.array("amplitude", (dim,), zeros), omega=lt.array("omega", (dim,), zeros),
        phase=lt.array("phase", (dim,), zeros))
    lt.finish()
    return leader


def _parse_control(ct: _Reader) -> ControlConfig:
    """``[control]``: the gains of eqs. (2), (6), (7), the field's rate, the estimator start."""
    k1 = ct.number("k1", positive=True, maximum=MAX_GAIN)
    k2 = ct.number("k2", positive=True, maximum=MAX_GAIN)
    gamma_arr = ct.array("gamma", (3,))
    if np.any(gamma_arr <= 0) or np.any(gamma_arr > MAX_GAIN):
        raise ct.err("gamma", f"expected three positive estimator gains <= {MAX_GAIN:g}, found "
                              f"{gamma_arr.tolist()}")
    rate_hz = ct.number("rate_hz", 100.0, minimum=CONTROL_RATE_HZ[0],
                        maximum=CONTROL_RATE_HZ[1])
    estimator_init = ct.string("estimator_init", "zero", choices=("zero", "leader"))
    ct.finish()
    return ControlConfig(k1, k2, (float(gamma_arr[0]), float(gamma_arr[1]),
                                  float(gamma_arr[2])), rate_hz, estimator_init)


def _check_estimator_stable(source: str, n: int, edges: Sequence[tuple[int, int]],
                            linked: Sequence[int], control: ControlConfig) -> None:
    """Raise unless eq. (2) is stable on this graph with these gains (Routh-Hurwitz, see
    :func:`smallest_graph_eigenvalue`)."""
    mu_min = smallest_graph_eigenvalue(n, edges, linked)
    mu_needed = control.gamma[0] / (control.gamma[1] * control.gamma[2])
    if mu_min <= mu_needed:
        raise ScenarioError(source, "graph", f"the leader estimator (eq. 2) would be unstable: "
                            f"the smallest eigenvalue of L + B is {mu_min:.4g}, and the gains "
                            f"need more than gamma1/(gamma2 gamma3) = {mu_needed:.4g} "
                            "(Routh-Hurwitz); add leader-linked slots or edges")


def _parse_assignment(at: _Reader, n: int) -> AssignmentConfig:
    """``[assignment]``: the policy, Algorithm 1's instants, criterion and range; what is
    left out gets the policy's default (POLICY_DEFAULTS)."""
    policy = at.string("policy", DEFAULT_POLICY, choices=POLICIES)
    crit0, period0, swaps0 = POLICY_DEFAULTS[policy]
    assignment = AssignmentConfig(
        enabled=at.boolean("enabled", True),
        # instants closer than the fastest control tick could not be told apart
        period_s=at.number("period_s", period0, minimum=1.0 / CONTROL_RATE_HZ[1],
                           maximum=3600.0),
        start_s=at.number("start_s", 0.0, nonneg=True, maximum=MAX_DURATION_S),
        criterion=at.string("criterion", crit0, choices=CRITERIA),
        comm_range_m=at.number("comm_range_m", positive=True, maximum=MAX_RANGE_M),
        max_swaps_per_instant=at.integer("max_swaps_per_instant",
                                         max(1, n // 2) if swaps0 is None else swaps0,
                                         minimum=1, maximum=max(1, n // 2)),
        min_gain=at.number("min_gain", DEFAULT_MIN_GAIN, nonneg=True, maximum=MAX_MIN_GAIN),
        policy=policy,
        max_cycle_len=at.integer("max_cycle_len", CYCLE_LEN_DEFAULTS[policy], minimum=2,
                                 maximum=MAX_CYCLE_LEN),
    )
    if policy == "paper" and assignment.max_cycle_len != 2:
        raise at.err("max_cycle_len", f"the paper policy exchanges pairs only (max_cycle_len "
                     f"= 2), found {assignment.max_cycle_len}; set policy = \"auction\" for "
                     "cycles")
    assignment = replace(assignment, **_parse_schedule(at, assignment.period_s))
    at.finish()
    return assignment


def _parse_schedule(at: _Reader, period_s: float) -> dict[str, Any]:
    """``schedule``, ``growth``, ``period_max_s`` of ``[assignment]`` (SCHEDULES); the
    growth and the longest gap only with a geometric schedule, whose first gap is
    ``period_s``."""
    schedule = at.string("schedule", "even", choices=SCHEDULES)
    if schedule == "even":
        for key in ("growth", "period_max_s"):
            if at.has(key):
                raise at.err(key, 'is used only with schedule = "geometric"')
        return {"schedule": schedule}
    growth = at.number("growth", GEOMETRIC_DEFAULTS[0], minimum=1.0, maximum=100.0)
    period_max = at.number("period_max_s", max(period_s, GEOMETRIC_DEFAULTS[1]),
                           minimum=period_s, maximum=3600.0)
    return {"schedule": schedule, "growth": growth, "period_max_s": period_max}


def _parse_initial(it: _Reader, n: int, dim: int) -> InitialConfig:
    """``[initial]``: explicit (n, d) states, or low/high boxes given in pairs."""
    initial = InitialConfig(
        positions=it.array("positions", (n, dim), None),
        velocities=it.array("velocities", (n, dim), None),
        position_low=it.array("position_low", (dim,), None),
        position_high=it.array("position_high", (dim,), None),
        velocity_low=it.array("velocity_low", (dim,), None),
        velocity_high=it.array("velocity_high", (dim,), None),
    )
    if initial.positions is None and (initial.position_low is None or
                                      initial.position_high is None):
        raise it.err("positions", "expected either positions or position_low/position_high")
    for lo, hi, nm in ((initial.position_low, initial.position_high, "position"),
                       (initial.velocity_low, initial.velocity_high, "velocity")):
        if (lo is None) != (hi is None):
            raise it.err(f"{nm}_low", f"{nm}_low and {nm}_high must be given together")
        if lo is not None and hi is not None and np.any(lo > hi):
            raise it.err(f"{nm}_low", f"expected {nm}_low <= {nm}_high on every axis")
    it.finish()
    return initial


def _parse_plant(pt: _Reader, dim: int) -> PlantConfig:
    """``[plant]``: the vehicle model and, for the quadrotor, its ``[plant.quadrotor]``
    parameters (numbers, passed to the model as they are)."""
    model = pt.string("model", "double_integrator", choices=("double_integrator", "quadrotor"))
    if model == "quadrotor" and dim != 3:
        raise pt.err("model", "the quadrotor model needs dim = 3")
    physics_dt_s = pt.number("physics_dt_s", 0.001, minimum=1.0 / PHYSICS_RATE_HZ[1],
                             maximum=1.0 / PHYSICS_RATE_HZ[0])
    max_accel = pt.number("max_accel_m_s2", 50.0, positive=True, maximum=1000.0)
    quad: dict[str, float] = {}
    if pt.has("quadrotor"):
        qt = pt.table_reader("quadrotor")
        for key in list(qt.table):
            if key not in QUADROTOR_MAX:
                raise qt.err(key, "unknown key (known here: "
                                  f"{', '.join(sorted(QUADROTOR_MAX))})")
            zero = key in QUADROTOR_ZERO_ALLOWED
            quad[key] = qt.number(key, positive=not zero, nonneg=zero,
                                  maximum=QUADROTOR_MAX[key])
        qt.finish()
    pt.finish()
    return PlantConfig(model, physics_dt_s, max_accel, quad)


# the field's sample age the margin covers: a 20 Hz beacon (50 ms) plus delivery (p99
# ~20 ms on a loaded 2-core machine, README benchmarks); docs/safety.md derives the margin
SAFETY_SAMPLE_AGE_S = 0.07


def safety_margin_m(brake_m_s2: float, sample_age_s: float, lag_s: float) -> float:
    """Margin added to the separation (docs/safety.md): a neighbour propagated at constant
    velocity over ``sample_age_s`` is off by at most brake tau^2 / 2 while both brake at
    <= brake, and a command realised ``lag_s`` late closes at most brake lag^2 more per
    vehicle of the pair."""
    return brake_m_s2 * (0.5 * sample_age_s ** 2 + lag_s ** 2)


def _parse_safety(st: _Reader, plant: PlantConfig, goals: np.ndarray) -> SafetyConfig:
    """``[safety]``; defaults derive from the vehicle model (docs/scenario-format.md)."""
    quad = plant.model == "quadrotor"
    arm = float(plant.quadrotor.get("arm", 0.1))
    enabled = st.boolean("enabled", True)
    # double integrators are points in the paper; the default is a Crazyflie-class
    # vehicle (~0.1 m across), which Example 1's 1.4 m start box suits
    sized = st.has("vehicle_radius_m")
    radius = st.number("vehicle_radius_m", arm if quad else 0.05, positive=True, maximum=100.0)
    n = goals.shape[0]
    pair = (0, 0)
    if n > 1:
        gd = np.linalg.norm(goals[:, None, :] - goals[None, :, :], axis=-1)
        gd[np.diag_indices(n)] = np.inf
        k = int(np.argmin(gd))
        pair = divmod(k, n)
        spacing = float(gd.flat[k])
    else:
        spacing = math.inf
    given = st.has("min_separation_m")
    if not given and not sized and spacing < 4.0 * radius:
        # nothing about the vehicles was written: what is wrong is the goals
        raise ScenarioError(st.source, "slots.goals",
                            f"goals {pair[0] + 1} and {pair[1] + 1} are {spacing:.4g} m apart: "
                            f"expected at least 4 x vehicle_radius_m = {4 * radius:.4g} m "
                            f"(the {plant.model} default radius {radius:g} m; two vehicles "
                            "on goals closer than that cannot keep a separation)")
    min_sep = st.number("min_separation_m", min(4.0 * radius, 0.5 * spacing), positive=True)
    if min_sep < 2.0 * radius:
        raise (st.err("min_separation_m", f"expected at least 2 x vehicle_radius_m = "
                                          f"{2 * radius:.4g} m (closer is contact), "
                                          f"found {min_sep}") if given else
               st.err("vehicle_radius_m", f"{radius} m: two vehicles this big cannot keep "
                                          f"apart on goals {spacing:.4g} m apart (the "
                                          f"default separation is at most half of that)"))
    if quad:
        tilt = float(plant.quadrotor.get("max_tilt_rad", 0.7))
        g = float(plant.quadrotor.get("g", 9.81))
        lateral = min(plant.max_accel_m_s2, g * math.tan(min(tilt, 1.5)))
        lag = 2.0 / float(plant.quadrotor.get("ref_omega", 30.0))
    else:
        lateral, lag = plant.max_accel_m_s2, 0.0
    # a quarter of what the vehicle can do: the rest is headroom for several neighbours'
    # constraints at once (the QP's answer is clamped to the vehicle's limit)
    brake = st.number("max_brake_m_s2", 0.25 * lateral, positive=True)
    if brake > plant.max_accel_m_s2:
        raise st.err("max_brake_m_s2", f"expected at most [plant] max_accel_m_s2 = "
                                       f"{plant.max_accel_m_s2:g}, found {brake}")
    gain = st.number("barrier_gain_per_s", 3.0, positive=True, maximum=MAX_GAIN)
    lag = st.number("response_lag_s", lag, nonneg=True, maximum=10.0)
    # at least 5 % of the separation: the ages of the vehicles' own states (100 Hz
    # LOCAL_POSITION_NED, not propagated) and the 10 ms zero-order hold of the command are
    # not in the formula (docs/safety.md)
    margin = st.number("margin_m", max(safety_margin_m(brake, SAFETY_SAMPLE_AGE_S, lag),
                                       0.05 * min_sep), nonneg=True)
    if min_sep + margin >= spacing:
        raise st.err("min_separation_m", f"min_separation_m + margin_m = "
                                         f"{min_sep + margin:.4g} m: expected less than the "
                                         f"smallest goal spacing {spacing:.4g} m (two goals "
                                         f"closer than the separation cannot both be held)")
    st.finish()
    return SafetyConfig(enabled, min_sep, radius, brake, gain, margin, lag, lateral)


def _parse_edges(r: _Reader, raw: Any, n: int) -> list[tuple[int, int]]:
    if not isinstance(raw, list):
        raise r.err("edges", "expected a list of [slot, slot] pairs")
    out: list[tuple[int, int]] = []
    seen: set[tuple[int, int]] = set()
    for e in raw:
        if (not isinstance(e, list) or len(e) != 2 or
                any(isinstance(x, bool) or not isinstance(x, int) for x in e)):
            raise r.err("edges", f"expected [slot, slot] integer pairs, found {e!r}")
        i, j = int(e[0]), int(e[1])
        if not (1 <= i <= n and 1 <= j <= n):
            raise r.err("edges", f"expected slot ids in 1..{n}, found {e!r}")
        if i == j:
            raise r.err("edges", f"self-loop {e!r} is not allowed")
        key = (min(i, j), max(i, j))
        if key not in seen:
            seen.add(key)
            out.append(key)
    return out


def smallest_graph_eigenvalue(n: int, edges: Sequence[tuple[int, int]],
                              linked: Sequence[int]) -> float:
    """Smallest eigenvalue mu_min of H = L_F + B over slots (1-based edges and links).

    Eq. (2)'s error dynamics decouple along H's eigenvectors into
    s^3 + g3 mu s^2 + g2 mu s + g1 mu, Hurwitz iff g2 g3 mu > g1 (Routh-Hurwitz): positive
    gains alone (the paper's claim after eq. (4)) are not enough when mu_min is small.
    """
    import scipy.sparse as sp
    from scipy.sparse.linalg import eigsh

    rows = [i - 1 for i, _ in edges] + [j - 1 for _, j in edges]
    cols = [j - 1 for _, j in edges] + [i - 1 for i, _ in edges]
    adj = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    b = np.zeros(n)
    b[[k - 1 for k in linked]] = 1.0
    h = sp.diags(np.asarray(adj.sum(axis=1)).ravel() + b) - adj
    if n <= 1500:
        return float(np.linalg.eigvalsh(h.toarray())[0])
    val = eigsh(h.tocsc(), k=1, sigma=0.0, which="LM", return_eigenvectors=False)
    return float(val[0])


def _unreached_from_leader(n: int, edges: Sequence[tuple[int, int]],
                           linked: Sequence[int]) -> list[int]:
    adj: dict[int, list[int]] = {k: [] for k in range(1, n + 1)}
    for i, j in edges:
        adj[i].append(j)
        adj[j].append(i)
    seen = set(linked)
    stack = list(linked)
    while stack:
        k = stack.pop()
        for m in adj[k]:
            if m not in seen:
                seen.add(m)
                stack.append(m)
    return [k for k in range(1, n + 1) if k not in seen]
