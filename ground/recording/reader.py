"""Reading a ``goalswap record`` MCAP file back into plain arrays.

:func:`load_recording` streams the file once (so a file whose recorder was killed before it
wrote the summary still reads, flagged ``truncated``), decodes the JSON messages by their
schema (``goalswap.<Kind>``, ground/recording/schemas.py) and groups them:

* ``leader``: the ``leader/state`` samples, sorted by receive time;
* ``estimates[agent]``: each follower's broadcasts from ``ctl/<id>`` and ``est/<cell>/<id>``
  (the beacon repeats a ctl payload: duplicates by stamp are dropped), sorted by stamp;
* ``truth[vehicle]``: plant ground truth; ``telemetry``, ``events``, ``plant_stats``: lists
  with receive times; ``liveliness``: (receive time, key, alive) of every liveliness token
  change (``alive/<id>``, ``ready/<id>``, ``leader/alive``).

Sender binding (issue 11): the file keeps every raw sample as recorded, but these decoded
views do not believe one whose claimed sender is not the one its topic names
(gscommon/binding.py): it is skipped and counted (``counts["sender_mismatch"]``), so plots
and the field-run figures never draw a forged agent's data as another's.

Plausibility: what the agents would not have used does not enter the series either. A sample
naming an agent or vehicle outside the scenario's 1..N, stamped more than
``STAMP_SLACK_S`` away from its series' usual stamp-to-receive offset (a forged t of 2^63,
or -9e18 s), or more than ``POSITION_SLACK_M`` from its series' median position (a forged
1e15 m) is skipped and counted (``counts["implausible"]``); found by a new user's fuzzing
of a live swarm, whose summary showed an int V dt of 1.8e49 the agents never saw.

Times: ``rx_ns`` is the recorder's receive wall clock (MCAP log_time, ns since the epoch);
the payloads keep their own clocks (see docs/recording.md). What turns these into the
simulator's ``RunResult`` is ground/recording/field_run.py.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import InvalidMagic
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from ground.recording.record import META_NAME, SCENARIO_ATTACHMENT
from ground.recording.schemas import (
    LIVELINESS,
    RAW_ENCODING,
    SCHEMAS,
    VERSION_CHANGES,
    message_from_json,
    schema_version,
)
from gscommon.binding import sender_mismatch
from gscommon.errors import GoalswapError
from gscommon.plant_stats import PlantStats, decode_plant_stats, encode_plant_stats
from gscommon.truth import TruthDecodeError, TruthSample, decode_truth, encode_truth
from gscommon.wire import (
    CommandAck,
    Estimate,
    Event,
    LeaderState,
    Telemetry,
    WireError,
    decode,
    encode,
)

__all__ = ["EstimateSeries", "LeaderSeries", "Recording", "RecordingError", "TruthSeries",
           "load_recording"]


class RecordingError(GoalswapError):
    """A recording that cannot be read or used (names the file and what is missing)."""


@dataclass(frozen=True)
class LeaderSeries:
    """Leader samples, m of them, sorted by receive time."""

    rx_ns: np.ndarray  # (m,) int64 receive wall clock [ns since epoch]
    t_s: np.ndarray  # (m,) mission clock [s]
    stamp_s: np.ndarray  # (m,) wall clock of the sample [s since epoch]
    running: np.ndarray  # (m,) bool
    p: np.ndarray  # (m, d) [m]
    v: np.ndarray  # (m, d) [m/s]
    u: np.ndarray  # (m, d) [m/s^2]


@dataclass(frozen=True)
class EstimateSeries:
    """One follower's broadcasts, m of them, sorted by stamp (duplicates removed)."""

    agent: int
    rx_ns: np.ndarray  # (m,) int64
    stamp_s: np.ndarray  # (m,) validity time of est, wall clock [s since epoch]
    slot: np.ndarray  # (m,) int, 0-based slot index
    epoch: np.ndarray  # (m,) int
    p: np.ndarray  # (m, d) [m], sampled one control period before stamp_s
    v: np.ndarray  # (m, d) [m/s]
    est: np.ndarray  # (m, 3, d) p_hat0, v_hat0, u_hat0 at stamp_s


@dataclass(frozen=True)
class TruthSeries:
    vehicle_id: int
    rx_ns: np.ndarray  # (m,) int64
    t_plant_s: np.ndarray  # (m,) plant clock [s since the plant started]
    pos_m: np.ndarray  # (m, 3) paper frame
    vel_m_s: np.ndarray  # (m, 3)


@dataclass
class Recording:
    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    scenario_toml: str | None = None
    leader: LeaderSeries | None = None
    estimates: dict[int, EstimateSeries] = field(default_factory=dict)
    truth: dict[int, TruthSeries] = field(default_factory=dict)
    telemetry: list[tuple[int, Telemetry]] = field(default_factory=list)
    events: list[tuple[int, Event]] = field(default_factory=list)
    acks: list[tuple[int, CommandAck]] = field(default_factory=list)
    plant_stats: list[tuple[int, PlantStats]] = field(default_factory=list)
    liveliness: list[tuple[int, str, bool]] = field(default_factory=list)  # rx, key, alive
    counts: Counter[str] = field(default_factory=Counter)  # messages per kind, "raw", "bad"
    topics: dict[str, str] = field(default_factory=dict)  # topic -> kind (or "raw")
    truncated: bool = False

    @property
    def swarm(self) -> str:
        return self.metadata.get(META_NAME, {}).get("swarm", "")


def _records(path: Path, rec: Recording) -> list[object]:
    out: list[object] = []
    try:
        with open(path, "rb") as f:
            try:
                for r in StreamReader(f, record_size_limit=1 << 30).records:
                    out.append(r)
            except InvalidMagic:
                if not out:
                    raise RecordingError(f"{path}: not an MCAP file") from None
                rec.truncated = True
            except Exception:  # noqa: BLE001 - mcap and its decompressors (zstd, lz4) raise
                # many types on a corrupt file (tests/fuzz found ZstdError escaping)
                if not out:
                    raise RecordingError(f"{path}: not a readable MCAP file") from None
                rec.truncated = True  # recorder killed before the summary: keep what is there
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise RecordingError(f"{path}: is a directory, expected an .mcap file") from None
    except PermissionError:
        raise RecordingError(f"{path}: permission denied") from None
    return out


@dataclass
class _Grouped:
    """What :func:`load_recording` turns into series once the file is read."""

    leader: list[tuple[int, LeaderState]] = field(default_factory=list)
    ests: dict[int, list[tuple[int, Estimate]]] = field(default_factory=dict)
    truth: dict[int, list[tuple[int, TruthSample]]] = field(default_factory=dict)


def load_recording(path: str | os.PathLike[str]) -> Recording:
    """Read an MCAP file written by ``goalswap record``. Raises :class:`RecordingError` for a
    missing file or one that is not MCAP; payloads that do not fit their schema are counted
    (``counts["bad"]``) and skipped."""
    p = Path(path)
    rec = Recording(p)
    schemas: dict[int, str] = {}  # schema id -> kind ("" for a schema not ours)
    channels: dict[int, str] = {}  # channel id -> kind ("raw", "" for none of ours)
    topic_of: dict[int, str] = {}  # channel id -> topic (the zenoh key)
    got = _Grouped()
    for r in _records(p, rec):
        if isinstance(r, Schema):
            schemas[r.id] = _schema_kind(p, r)
        elif isinstance(r, Channel):
            channels[r.id] = _channel_kind(r, schemas)
            topic_of[r.id] = r.topic
            rec.topics[r.topic] = channels[r.id] or "unknown"
        elif isinstance(r, Metadata):
            rec.metadata[r.name] = dict(r.metadata)
        elif isinstance(r, Attachment):
            if r.name == SCENARIO_ATTACHMENT:
                rec.scenario_toml = r.data.decode(errors="replace")
        elif isinstance(r, Message):
            _take(rec, got, channels.get(r.channel_id, ""), r, topic_of.get(r.channel_id, ""))
    _plausible(rec, got)
    rec.leader = _leader_series(got.leader)
    rec.estimates = {a: s for a, lst in sorted(got.ests.items())
                     if (s := _estimate_series(a, lst)) is not None}
    rec.truth = {v: _truth_series(v, lst) for v, lst in sorted(got.truth.items())}
    rec.telemetry.sort(key=lambda x: x[0])
    rec.events.sort(key=lambda x: x[0])
    rec.liveliness.sort(key=lambda x: x[0])
    return rec


# how far a series' stamp-to-receive offset may stray: generous, since the plant's clock runs
# at its real-time factor (0.99 on a loaded machine: 36 s an hour); a forgery's is absurd
STAMP_SLACK_S = 3600.0
POSITION_SLACK_M = 10_000.0  # from the series' median position


def _scenario_n(rec: Recording) -> int | None:
    """The number of slots of the recorded scenario (None: not recorded or unreadable)."""
    import tomllib

    if rec.scenario_toml is None:
        return None
    try:
        goals = tomllib.loads(rec.scenario_toml)["slots"]["goals"]
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        return None
    return len(goals) if isinstance(goals, list) else None


def _keep_plausible(rec: Recording, items: list[tuple[int, Any]],
                    stamp_s: Callable[[Any], float], pos: Callable[[Any], Any]) -> list[Any]:
    """``items`` (rx_ns, msg) without the samples whose stamp or position is far from the
    series' median (module doc, "Plausibility"); the dropped ones counted."""
    if not items:
        return items
    off = np.array([rx * 1e-9 - stamp_s(m) for rx, m in items])
    p = np.array([pos(m) for _, m in items], dtype=float)
    if p.ndim != 2:  # mixed dimensions: the series builders keep the common one
        p = np.zeros((len(items), 1))
    with np.errstate(invalid="ignore", over="ignore"):
        ok = ((np.abs(off - np.median(off)) <= STAMP_SLACK_S)
              & (np.linalg.norm(p - np.median(p, axis=0), axis=1) <= POSITION_SLACK_M))
    rec.counts["implausible"] += int(np.count_nonzero(~ok))
    return [x for x, k in zip(items, ok.tolist(), strict=True) if k]


def _plausible(rec: Recording, got: _Grouped) -> None:
    """Filter the grouped samples in place (module doc, "Plausibility")."""
    n = _scenario_n(rec)
    if n is not None:
        for a in [a for a in got.ests if not 1 <= a <= n]:
            rec.counts["implausible"] += len(got.ests.pop(a))
        for v in [v for v in got.truth if not 1 <= v <= n]:
            rec.counts["implausible"] += len(got.truth.pop(v))
    got.leader = _keep_plausible(rec, got.leader, lambda m: m.stamp_us * 1e-6,
                                 lambda m: m.p)
    for a, ests in got.ests.items():
        got.ests[a] = _keep_plausible(rec, ests, lambda m: m.t_us * 1e-6, lambda m: m.p)
    for v, truth in got.truth.items():
        got.truth[v] = _keep_plausible(rec, truth, lambda m: m.t_s, lambda m: m.pos_m)


def _schema_kind(path: Path, r: Schema) -> str:
    """The kind of one of our schemas (its version checked), "" for any other."""
    name = r.name.removeprefix("goalswap.")
    if name not in SCHEMAS:
        return ""
    _check_version(path, name, schema_version(r.data))
    return name


def _channel_kind(r: Channel, schemas: dict[int, str]) -> str:
    if r.message_encoding == RAW_ENCODING:
        return "raw"
    return schemas.get(r.schema_id, "") if r.message_encoding == "json" else ""


def _take(rec: Recording, got: _Grouped, kind: str, r: Message, topic: str = "") -> None:
    """Count one message of a channel of ``kind`` (on ``topic``); validate and keep ours
    unless its claimed sender is not its topic's."""
    if kind in ("raw", "") or kind == LIVELINESS:
        rec.counts[kind or "unknown"] += 1
        if kind == LIVELINESS:
            _take_liveliness(rec, r)
        return
    try:
        msg = _validated(message_from_json(kind, r.data))
    except (ValueError, TypeError, KeyError, WireError, TruthDecodeError):
        rec.counts["bad"] += 1
        return
    if sender_mismatch("/".join(topic.split("/")[:2]), topic, msg) is not None:
        rec.counts["sender_mismatch"] += 1
        return
    rec.counts[kind] += 1
    rx = int(r.log_time)
    if isinstance(msg, LeaderState):
        got.leader.append((rx, msg))
    elif isinstance(msg, Estimate):
        got.ests.setdefault(msg.agent, []).append((rx, msg))
    elif isinstance(msg, TruthSample):
        got.truth.setdefault(msg.vehicle_id, []).append((rx, msg))
    elif isinstance(msg, Telemetry):
        rec.telemetry.append((rx, msg))
    elif isinstance(msg, Event):
        rec.events.append((rx, msg))
    elif isinstance(msg, CommandAck):
        rec.acks.append((rx, msg))
    elif isinstance(msg, PlantStats):
        rec.plant_stats.append((rx, msg))


def _take_liveliness(rec: Recording, r: Message) -> None:
    try:
        obj = json.loads(r.data)
        key, alive = obj["key"], obj["alive"]
    except (ValueError, TypeError, KeyError):
        rec.counts["bad"] += 1
        return
    if isinstance(key, str) and isinstance(alive, bool):
        rec.liveliness.append((int(r.log_time), key, alive))
    else:
        rec.counts["bad"] += 1


def _check_version(path: Path, kind: str, version: int | None) -> None:
    """Refuse a recording whose ``kind`` was recorded at a version whose fields meant
    something else (the reader would misread them, e.g. 0-based slots as 1-based)."""
    want = SCHEMAS[kind]["version"]
    if version == want or version is None:  # None: not our schema, its payloads are counted
        return
    changes = VERSION_CHANGES.get(kind, {})
    why = "; ".join(changes[v] for v in sorted(changes) if version < v <= want)
    raise RecordingError(f"{path}: goalswap.{kind} recorded at version {version}, this "
                         f"goalswap reads version {want}" + (f" ({why})" if why else "")
                         + ": read it with the goalswap version that recorded it")


def _validated(msg: object) -> object:
    """The message as the wire codec validates it (types, lengths, finite numbers): a file
    not written by ``goalswap record`` must not put strings or NaN into the arrays."""
    if isinstance(msg, TruthSample):
        return decode_truth(encode_truth(msg))
    if isinstance(msg, PlantStats):
        return decode_plant_stats(encode_plant_stats(msg))
    return decode(encode(msg))  # type: ignore[arg-type]


def _leader_series(items: list[tuple[int, LeaderState]]) -> LeaderSeries | None:
    dims = Counter(len(m.p) for _, m in items)
    if not dims:
        return None
    d = dims.most_common(1)[0][0]
    items = sorted((x for x in items if len(x[1].p) == d), key=lambda x: x[0])
    return LeaderSeries(np.array([rx for rx, _ in items], dtype=np.int64),
                        np.array([m.t_us * 1e-6 for _, m in items]),
                        np.array([m.stamp_us * 1e-6 for _, m in items]),
                        np.array([m.running for _, m in items], dtype=bool),
                        np.array([m.p for _, m in items], dtype=float).reshape(-1, d),
                        np.array([m.v for _, m in items], dtype=float).reshape(-1, d),
                        np.array([m.u for _, m in items], dtype=float).reshape(-1, d))


def _estimate_series(agent: int, items: list[tuple[int, Estimate]]) -> EstimateSeries | None:
    dims = Counter(len(m.p) for _, m in items)
    if not dims:
        return None
    d = dims.most_common(1)[0][0]
    by_stamp: dict[int, tuple[int, Estimate]] = {}
    for rx, m in items:
        if len(m.p) == d and (m.t_us not in by_stamp or rx < by_stamp[m.t_us][0]):
            by_stamp[m.t_us] = (rx, m)
    rows = [by_stamp[k] for k in sorted(by_stamp)]
    return EstimateSeries(agent, np.array([rx for rx, _ in rows], dtype=np.int64),
                          np.array([m.t_us * 1e-6 for _, m in rows]),
                          np.array([m.slot for _, m in rows], dtype=int),
                          np.array([m.epoch for _, m in rows], dtype=int),
                          np.array([m.p for _, m in rows], dtype=float).reshape(-1, d),
                          np.array([m.v for _, m in rows], dtype=float).reshape(-1, d),
                          np.array([m.est for _, m in rows], dtype=float).reshape(-1, 3, d))


def _truth_series(vid: int, items: list[tuple[int, TruthSample]]) -> TruthSeries:
    items = sorted(items, key=lambda x: (x[1].t_s, x[0]))
    return TruthSeries(vid, np.array([rx for rx, _ in items], dtype=np.int64),
                       np.array([m.t_s for _, m in items]),
                       np.array([m.pos_m for _, m in items], dtype=float).reshape(-1, 3),
                       np.array([m.vel_m_s for _, m in items], dtype=float).reshape(-1, 3))
