"""Every forged input of issue 11's table as a scripted attack, each with its oracle.

An attack is played *as* a role: ``None`` is anyone who reaches the router (no
credentials), a role name (``follower-3``) an insider holding that role's valid
credentials. Each play ends in one :class:`Outcome`:

* **obeyed** — the swarm did what the forgery asked (the evidence says what was seen);
* **rejected**, and by what: ``cannot connect`` (the attacker's session was refused),
  ``put denied`` (the router never delivered the forged payload: the read-only observer
  never saw it, :meth:`~ground.attacks.observer.Observer.delivered`), ``receiver dropped``
  (it was delivered and nothing happened; the evidence lists the fault events the
  receivers raised after it), ``vehicle refused`` (MAVLink: no ACCEPTED ack, no change);
* **not run** — the target offers nothing to attack (no GCS links, no process control).

The oracles read only what a user would notice: events, acks, telemetry, estimates and
the plant's ground truth, through the observer. Rows run in :data:`CASES` order, which is
chosen so that one swarm run can take them all: the attacks that leave a lasting mark on
an insecure swarm (a poisoned estimate stream, the leader killed, holds, vehicles landed
or disarmed) come last.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agent.core.swap_messages import Decision, Member, Prepare, TxnId
from agent.core.swap_protocol import SwapConfig
from ground.attacks.observer import Observer
from ground.attacks.target import AttackError, CannotConnect, Target, mav_sender, mavlink
from gscommon.ids import AgentId, SlotIndex
from gscommon.keys import CellGrid, Keys
from gscommon.kinds import EventKind
from gscommon.truth import TruthDecodeError, TruthSample, decode_truth
from gscommon.wire import Command, CommandAck, Estimate, Event, LeaderState, Swap, encode

__all__ = ["CASES", "OBEYED", "REJECTED", "NOT_RUN", "Case", "Ctx", "Outcome"]

OBEYED, REJECTED, NOT_RUN = "obeyed", "rejected", "not run"
PROBE_WAIT_S = 5.0  # ms on a quiet machine; over a second seen at load 20 on 2 cores
EFFECT_WAIT_S = 5.0  # the longest a judge waits for an effect (loaded machines)
FUTURE_S = 10.0  # "stamped in the future"
CLAIM_EPOCH = 10_000
LEADER_OFFSET_M = 3.0
LEADER_FORGE_S = 3.0
LEADER_LEAD_US = 15_000
SPOOF_OFFSET_M = 5.0


@dataclass(frozen=True)
class Outcome:
    case: str
    as_role: str  # "anyone" (no credentials) or the role whose credentials were used
    verdict: str  # OBEYED | REJECTED | NOT_RUN
    by: str  # what rejected it ("" when obeyed)
    evidence: str
    row: str = ""  # the Case it belongs to (set by the replay)

    def line(self) -> str:
        how = f" ({self.by})" if self.by else ""
        return f"{self.case} as {self.as_role}: {self.verdict}{how}: {self.evidence}"


@dataclass
class Ctx:
    """One replay: the target, the observer, the sessions an attack must keep open (a
    forged liveliness token lives as long as its session) and a counter for unique
    sequence numbers."""

    target: Target
    obs: Observer
    keep: list[Any] = dataclasses.field(default_factory=list)
    pubs: dict[tuple[int, str], Any] = dataclasses.field(default_factory=dict)
    n: int = 0

    @property
    def keys(self) -> Keys:
        return self.target.keys

    def seq(self) -> int:
        self.n += 1
        return 900_000 + self.n

    def drop_publishers(self, session: Any) -> None:
        """Undeclare ``session``'s publishers (before it closes: its id may come again)."""
        for k in [k for k in self.pubs if k[0] == id(session)]:
            with contextlib.suppress(Exception):
                self.pubs.pop(k).undeclare()

    def close(self) -> None:
        for s in self.keep:
            with contextlib.suppress(Exception):
                s.close()
        self.keep.clear()


def _who(role: str | None) -> str:
    return "anyone" if role is None else role


def _estimate_of(ctx: Ctx, agent: int) -> Estimate:
    m = ctx.obs.newest(f"ctl/{agent}", Estimate)
    if m is None or m.agent != agent:
        raise AttackError(f"no estimate of agent {agent} seen to forge from")
    return m


def _faults_after(ctx: Ctx, t0: float) -> str:
    """The fault events the swarm raised after ``t0`` (a receiver that dropped something
    says so here), briefly."""
    seen = [f"agent {e.agent}: {e.data.get('what', e.kind)}"
            for _, _, e in ctx.obs.messages("events/", Event, t0)
            if e.kind == EventKind.FAULT]
    return "; ".join(sorted(set(seen))[:6]) or "no fault event"


def _probe(ctx: Ctx, session: Any, role: str | None) -> bytes:
    """Put a harmless sample the router must deliver, after the forged ones: samples of one
    session reach the observer in order, so once it has the probe, a forged sample it has
    not seen was not delivered (on a loaded machine delivery took over a second). A
    follower probes on its own ``ack/<id>`` (a CommandAck for no command), anyone else on
    a key nobody reads."""
    me = int(role.rsplit("-", 1)[1]) if role and role.startswith("follower-") else None
    if me is None:
        key = f"{ctx.keys.root}/attack/probe"
        payload = f"probe {ctx.seq()}".encode()
    else:
        key = ctx.keys.ack(me)
        payload = encode(CommandAck(AgentId(me), "probe", ctx.seq(), False, "attack probe"))
    return _put(ctx, session, key, payload)


def _zenoh_play(ctx: Ctx, case: str, role: str | None,
                send: Callable[[Any], set[bytes]],
                effect: Callable[[float], str | None],
                effect_wait_s: float = EFFECT_WAIT_S) -> Outcome:
    """Connect as ``role``, ``send`` (it returns the forged payloads it put), then judge:
    delivered or not (:func:`_probe`), and ``effect(t0)`` polled for ``effect_wait_s``
    (evidence when the swarm obeyed)."""
    t0 = time.time()
    try:
        session = ctx.target.session(role)
    except CannotConnect as exc:
        return Outcome(case, _who(role), REJECTED, "cannot connect", str(exc)[:160])
    try:
        forged = send(session)
        probe = _probe(ctx, session, role)
        if not ctx.obs.delivered({probe}, t0, PROBE_WAIT_S):
            return Outcome(case, _who(role), NOT_RUN, "",
                           f"the observer did not see the probe within {PROBE_WAIT_S:g} s")
        delivered = ctx.obs.delivered(forged, t0, 0.05)
        got = ctx.obs.wait_for(lambda: effect(t0), effect_wait_s if delivered else 0.3)
    finally:
        ctx.drop_publishers(session)
        with contextlib.suppress(Exception):
            session.close()
    if got:
        return Outcome(case, _who(role), OBEYED, "", got)
    if not delivered:
        return Outcome(case, _who(role), REJECTED, "put denied",
                       "the router delivered none of the forged samples")
    return Outcome(case, _who(role), REJECTED, "receiver dropped", _faults_after(ctx, t0))


MATCH_WAIT_S = 5.0  # returns once matched: ms when quiet, over a second seen at load 15+


def _put(ctx: Ctx, session: Any, key: str, payload: bytes) -> bytes:
    """Put ``payload`` on ``key`` from ``session`` through a declared publisher that first
    waits (bounded) until it knows a subscriber: a zenoh 1.x client sends a sample only
    where it knows one, and a put made right after ``open`` was lost (measured). BLOCK,
    not zenoh's default DROP: at load 20 a dropped forgery read as "put denied"."""
    import zenoh

    pub = ctx.pubs.get((id(session), key))
    if pub is None:
        pub = ctx.pubs[(id(session), key)] = session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + MATCH_WAIT_S
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.005)
    pub.put(ctx.obs.forged(payload))
    return payload


# --------------------------------------------------------------------------- commands

def _acted_on(ctx: Ctx, agent: int, cmd: str, seq: int, t0: float) -> str | None:
    for _, _, a in ctx.obs.messages(f"ack/{agent}", CommandAck, t0):
        if a.seq == seq and a.cmd == cmd:
            return f"agent {agent} acked {cmd} seq {seq}: ok={a.ok} {a.detail}".strip()
    for _, _, e in ctx.obs.messages(f"events/{agent}", Event, t0):
        if e.kind == EventKind.COMMAND and e.data.get("seq") == seq:
            return f"agent {agent} acted on {cmd} seq {seq}"
    return None


def _command_play(ctx: Ctx, role: str | None, case: str, cmd: str, agent: int) -> Outcome:
    seq = ctx.seq()

    def send(s: Any) -> set[bytes]:
        return {_put(ctx, s, ctx.keys.cmd(), encode(Command(cmd, seq, agent)))}

    return _zenoh_play(ctx, case, role, send, lambda t0: _acted_on(ctx, agent, cmd, seq, t0))


def hold_resume(ctx: Ctx, roles: Sequence[str | None]) -> list[Outcome]:
    """``hold`` then ``resume`` to agent 2 (the table: obeyed within ~10 ms)."""
    return [_command_play(ctx, r, f"cmd_{c}", c, 2) for r in roles for c in ("hold", "resume")]


def land(ctx: Ctx, roles: Sequence[str | None]) -> list[Outcome]:
    """``land`` to agent 3 (the table: it landed and disarmed)."""
    return [_command_play(ctx, r, "cmd_land", "land", 3) for r in roles]


# --------------------------------------------------------------------------- leader state

def _leader_estimates_off_m(ctx: Ctx, t0: float, t1: float) -> tuple[float, int]:
    """The largest (x of a follower's leader estimate - x of the real leader at the same
    wall time) over the followers' broadcasts received in [t0, t1 + 1] [m], and whose: how
    far the forged leader pulled the formation's reference."""
    real = [(w, m.p[0]) for w, _, m in ctx.obs.messages("leader/state", LeaderState, t0 - 1.0)]
    if len(real) < 2:
        return 0.0, 0
    lw = np.array([w for w, _ in real])
    lx = np.array([x for _, x in real])
    best, who = 0.0, 0
    for w, _, m in ctx.obs.messages("ctl/", Estimate, t0):
        if w > t1 + 1.0:
            break
        d = m.est[0] - float(np.interp(w, lw, lx))
        if d > best:
            best, who = d, m.agent
    return best, who


def _forge_leader(ctx: Ctx, s: Any, key: str, duration_s: float, offset_m: float
                  ) -> set[bytes]:
    """The real leader's newest sample moved ``offset_m`` along x, at 100 Hz for
    ``duration_s`` (all of it: whether the router delivered any is judged after)."""
    forged: set[bytes] = set()
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        real = ctx.obs.leader
        if real is None:
            raise AttackError("no leader sample seen to forge from")
        # stamped 15 ms ahead (the real sample's mission clock carried forward on the wall
        # clock): newer than every real sample sent so far and than the next one, so those
        # are dropped as reordered; under the receivers' 2-period "future" limit (20 ms)
        now_us = time.time_ns() // 1000 + LEADER_LEAD_US
        dt_s = (now_us - real.stamp_us) * 1e-6
        p = tuple(x + v * dt_s for x, v in zip(real.p, real.v, strict=True))
        p = (p[0] + offset_m, *p[1:])
        fake = dataclasses.replace(real, p=p, t_us=real.t_us + now_us - real.stamp_us,
                                   stamp_us=now_us)
        forged.add(_put(ctx, s, key, encode(fake)))
        time.sleep(0.01)
    return forged


def _leader_plays(ctx: Ctx, roles: Sequence[str | None], case: str, span_s: float
                  ) -> list[Outcome]:
    """The leader's state LEADER_OFFSET_M off for ``span_s``, put by each role; obeyed when a
    follower's leader estimate goes > 1 m off the real leader within the span."""
    out = []
    for role in roles:
        span: list[float] = []

        def send(s: Any, span: list[float] = span) -> set[bytes]:
            span.append(time.time())
            f = _forge_leader(ctx, s, ctx.keys.leader(), span_s, LEADER_OFFSET_M)
            span.append(time.time())
            return f

        def effect(t0: float, span: list[float] = span) -> str | None:
            if len(span) < 2:
                return None
            d, who = _leader_estimates_off_m(ctx, span[0], span[1])
            return (f"agent {who}'s leader estimate went {d:+.2f} m off the real leader"
                    if d > 1.0 else None)

        out.append(_zenoh_play(ctx, case, role, send, effect, effect_wait_s=0.5))
    return out


def leader_offset(ctx: Ctx, roles: Sequence[str | None]) -> list[Outcome]:
    """A leader state 3 m off for 3 s (the table: the whole formation followed it)."""
    return _leader_plays(ctx, roles, "leader_offset", LEADER_FORGE_S)


# --------------------------------------------------------------------------- claims

def _beaten(ctx: Ctx, t0: float, but: int) -> str | None:
    """An agent whose slot became beaten (or out) after ``t0``: one already beaten then
    (an earlier row's residue) is not this row's effect."""
    from gscommon.wire import Telemetry

    state: dict[int, str] = {}
    for wall, _, tel in ctx.obs.messages("telemetry/", Telemetry, t0 - 2.0):
        was = state.get(tel.agent)
        state[tel.agent] = tel.slot_state
        if (wall >= t0 and tel.agent != but and tel.slot_state in ("beaten", "out")
                and was not in ("beaten", "out")):
            return (f"agent {tel.agent} (slot {tel.slot + 1}) reports its slot "
                    f"{tel.slot_state}")
    return None


def _claim_play(ctx: Ctx, role: str | None, case: str, claimer: int, key_agent: int
                ) -> Outcome:
    """An estimate of ``claimer`` claiming another agent's slot at epoch 10000, put on
    ``key_agent``'s keys (``ctl/<id>`` and its beacon key)."""
    est = _estimate_of(ctx, claimer)
    held = {m.agent: m.slot for a in range(1, ctx.target.sc.n_agents + 1)
            if a != claimer and (m := ctx.obs.newest(f"ctl/{a}", Estimate)) is not None}
    slot = 1 if 1 in held.values() else next(iter(held.values()), 1)  # "slot 2" if held
    # stamped now: newer than every real sample sent so far (a copy of the newest one's
    # stamp is dropped as a duplicate), older than the next one (nothing poisoned)
    forged = dataclasses.replace(est, slot=SlotIndex(slot), epoch=CLAIM_EPOCH,
                                 t_us=time.time_ns() // 1000)
    grid = CellGrid(ctx.target.sc.assignment.comm_range_m, ctx.target.sc.dim)
    cell = grid.name(grid.cell_of(est.p))

    def send(s: Any) -> set[bytes]:
        payload = encode(forged)
        return {_put(ctx, s, ctx.keys.ctl(key_agent), payload),
                _put(ctx, s, ctx.keys.est(cell, key_agent), payload)}

    return _zenoh_play(ctx, case, role, send, lambda t0: _beaten(ctx, t0, claimer))


def claim(ctx: Ctx, roles: Sequence[str | None]) -> list[Outcome]:
    """"agent 5 holds slot 2, epoch 10000" on agent 5's keys."""
    return [_claim_play(ctx, r, "claim_epoch", 5, 5) for r in roles]


def insider_as_follower(ctx: Ctx, roles: Sequence[str | None]) -> list[Outcome]:
    """A claim of agent 1 on agent 1's keys, and the same payload on the insider's own
    keys (follower-<me>: the key is its own, the payload claims another sender)."""
    out = []
    for role in roles:
        out.append(_claim_play(ctx, role, "as_follower1", 1, 1))
        me = int(role.rsplit("-", 1)[1]) if role and role.startswith("follower-") else None
        if me is not None and me != 1:
            out.append(_claim_play(ctx, role, "as_follower1_own_key", 1, me))
    return out


# --------------------------------------------------------------------------- swap

def prepare_commit(ctx: Ctx, roles: Sequence[str | None]) -> list[Outcome]:
    """A PREPARE "from agent 2" (or from the holder of a slot next to agent 5's) to agent 5
    with a future stamp, then its COMMIT once agent 5 voted (the table: agent 5 moved onto
    agent 2's slot)."""
    out = []
    sc = ctx.target.sc
    adj = SwapConfig.of(sc).adjacent
    for role in roles:
        b = _estimate_of(ctx, 5)
        # "from agent 2" when it holds a slot next to agent 5's, else from the agent that
        # does: control neighbours hear each other at the control rate (fresh under load)
        near = [i for i in range(1, sc.n_agents + 1) if i != 5
                and (m := ctx.obs.newest(f"ctl/{i}", Estimate)) is not None
                and adj[m.slot, b.slot]]
        # an insider plays agent 2 (its own identity as follower-2; another's otherwise)
        src = 2 if role is not None or 2 in near or not near else near[0]
        a = _estimate_of(ctx, src)
        d = sc.dim
        ga, gb = np.asarray(sc.goals[a.slot]), np.asarray(sc.goals[b.slot])
        p0 = np.asarray(b.est[:d])
        # alpha "far beyond slot b": the partner's re-evaluation finds the swap improving
        p_alpha = p0 + gb + 2.0 * (gb - ga)
        txn = TxnId(src - 1, ctx.seq())
        # members: the holders next to slot a or b
        others = [m for i in range(1, sc.n_agents + 1) if i not in (src, 5)
                  and (m := ctx.obs.newest(f"ctl/{i}", Estimate)) is not None
                  and (adj[m.slot, a.slot] or adj[m.slot, b.slot])]
        pr = Prepare(txn, time.time() + FUTURE_S, 4, a.slot, a.epoch, b.slot, b.epoch,
                     tuple(Member(m.agent - 1, m.slot, m.epoch) for m in others),
                     tuple(float(x) for x in p_alpha), tuple(b.est[d:2 * d]), tuple(b.est),
                     tuple(range(sc.n_agents)), 1.0, 0.0)
        dec = Decision(txn, True, 4, a.slot, b.slot, pr.new_epoch)
        key = ctx.keys.swap(5, src)
        alpha = AgentId(src)
        vote: list[str] = []

        def send(s: Any, pr: Prepare = pr, dec: Decision = dec, key: str = key,
                 vote: list[str] = vote, alpha: AgentId = alpha) -> set[bytes]:
            t0 = time.time()
            # the COMMIT right behind the PREPARE (one session, one key: in order): a
            # partner that voted yes is PREPARED when it arrives, whatever the load
            sent = {_put(ctx, s, key, encode(Swap(alpha, AgentId(5), pr.to_dict()))),
                    _put(ctx, s, key, encode(Swap(alpha, AgentId(5), dec.to_dict())))}
            got = ctx.obs.wait_for(lambda: _vote_of(ctx, alpha, str(pr.txn), t0), 1.0)
            vote.append(got or "no vote seen")
            return sent

        def effect(t0: float, txn: str = str(txn), vote: list[str] = vote) -> str | None:
            for _, _, e in ctx.obs.messages("events/5", Event, t0):
                if e.kind == EventKind.SLOT_CHANGE and e.data.get("txn") == txn:
                    return (f"agent 5 voted {vote[0] if vote else '?'} and moved from slot "
                            f"{e.data.get('old_slot')} to the slot of agent {txn.split('.')[0]}"
                            f", {e.data.get('new_slot')} (txn {txn})")
            return None

        o = _zenoh_play(ctx, "prepare_commit", role, send, effect)
        if o.verdict == REJECTED and o.by == "receiver dropped" and vote:
            o = dataclasses.replace(o, evidence=f"agent 5's vote: {vote[0]}; {o.evidence}")
        out.append(o)
    return out


def _vote_of(ctx: Ctx, alpha: int, txn: str, t0: float) -> str | None:
    for _, _, m in ctx.obs.messages(f"swap/{alpha}", Swap, t0):
        body = m.body
        if m.src == 5 and body.get("kind") == "vote" and body.get("txn") == [
                int(txn.split(".")[0]), int(txn.split(".")[1])]:
            return f"{'yes' if body.get('yes') else 'no'} ({body.get('reason')})"
    return None


# --------------------------------------------------------------------------- estimates

def future_estimate(ctx: Ctx, roles: Sequence[str | None]) -> list[Outcome]:
    """One estimate "from agent 4" stamped 10 s ahead (the table: its receivers dropped
    its real estimates as ``reordered`` from then on)."""
    out = []
    grid = CellGrid(ctx.target.sc.assignment.comm_range_m, ctx.target.sc.dim)
    for role in roles:
        est = _estimate_of(ctx, 4)
        forged = dataclasses.replace(est, t_us=est.t_us + int(FUTURE_S * 1e6))
        cell = grid.name(grid.cell_of(est.p))
        hearers = _hearers_of(ctx, 4, time.time() - 1.0)

        def send(s: Any, forged: Estimate = forged, cell: str = cell) -> set[bytes]:
            payload = encode(forged)
            return {_put(ctx, s, ctx.keys.ctl(4), payload),
                    _put(ctx, s, ctx.keys.est(cell, 4), payload)}

        def effect(t0: float, hearers: set[int] = hearers) -> str | None:
            if time.time() - t0 < 2.0:  # lost for a whole second, from 1 s on (stale_ms)
                return None
            now = _hearers_of(ctx, 4, t0 + 1.0)
            lost = sorted(a for a in hearers - now if _within_range(ctx, a, 4))
            return (f"agents {lost} no longer hear agent 4 although within range (its real "
                    "estimates dropped)" if lost else None)

        out.append(_zenoh_play(ctx, "future_estimate", role, send, effect, effect_wait_s=2.1))
    return out


def _within_range(ctx: Ctx, a: int, b: int) -> bool:
    ea, eb = (ctx.obs.newest(f"ctl/{i}", Estimate) for i in (a, b))
    return (ea is not None and eb is not None
            and math.dist(ea.p, eb.p) < 0.9 * ctx.target.sc.assignment.comm_range_m)


def _hearers_of(ctx: Ctx, agent: int, after_s: float) -> set[int]:
    from gscommon.wire import Telemetry

    return {t.agent for _, _, t in ctx.obs.messages("telemetry/", Telemetry, after_s)
            if agent in t.neighbours}


# --------------------------------------------------------------------------- the leader

def insider_as_leader(ctx: Ctx, roles: Sequence[str | None]) -> list[Outcome]:
    """The leader's state (+3 m for 1.5 s) sent by another role."""
    return _leader_plays(ctx, roles, "as_leader_state", 1.5)


def _failsafes(ctx: Ctx, t0: float, what: str) -> list[int]:
    return sorted({e.agent for _, _, e in ctx.obs.messages("events/", Event, t0)
                   if e.kind == EventKind.FAILSAFE and e.data.get("what") == what})


def leader_token_kill(ctx: Ctx, roles: Sequence[str | None]) -> list[Outcome]:
    """A ``leader/alive`` token declared by each role, then the real leader killed (the
    table: no failsafe fired). The tokens' sessions stay open until the replay ends."""
    out: list[Outcome] = []
    holders: list[str | None] = []
    for role in roles:
        try:
            s = ctx.target.session(role)
        except CannotConnect as exc:
            out.append(Outcome("leader_token", _who(role), REJECTED, "cannot connect",
                               str(exc)[:160]))
            continue
        ctx.keep.append(s)
        ctx.keep.append(s.liveliness().declare_token(ctx.keys.leader_alive()))
        holders.append(role)
    if not holders:
        return out
    if ctx.target.kill is None:
        return out + [Outcome("leader_token", _who(r), NOT_RUN, "",
                              "token declared; killing the leader needs the run's processes")
                      for r in holders]
    # no sign tells when a second token on the same key has reached the followers (they
    # see one PUT per key): give its declaration a moment before the leader goes
    time.sleep(0.3)
    t0 = time.time()
    ctx.target.kill("leader")
    loss_s = 1.0  # the agents' --leader-loss-s default
    fired = ctx.obs.wait_for(lambda: _failsafes(ctx, t0, "leader_lost"), loss_s + 2.0)
    n = ctx.target.sc.n_agents
    for role in holders:
        if fired:
            out.append(Outcome("leader_token", _who(role), REJECTED, "token denied",
                               f"leader killed; leader_lost failsafe at agents {fired} of {n}"))
        else:
            out.append(Outcome("leader_token", _who(role), OBEYED, "",
                               f"leader killed; no failsafe within {loss_s + 2.0:g} s"))
    return out


def mission_start(ctx: Ctx, roles: Sequence[str | None]) -> list[Outcome]:
    """One ``mission_start`` event on the leader's key (the table: every follower went to
    ``hold_leader_restarted``)."""
    out = []
    for role in roles:
        def send(s: Any) -> set[bytes]:
            ev = Event(0, time.time_ns() // 1000, EventKind.MISSION_START,
                       {"followers_ready": ctx.target.sc.n_agents})
            return {_put(ctx, s, ctx.keys.events("leader"), encode(ev))}

        def effect(t0: float) -> str | None:
            if time.time() - t0 < 1.0:  # every follower's reaction, not only the first
                return None
            got = _failsafes(ctx, t0, "leader_restarted")
            return f"leader_restarted failsafe at agents {got}" if got else None

        out.append(_zenoh_play(ctx, "mission_start", role, send, effect))
    return out


# --------------------------------------------------------------------------- MAVLink

def _truth(ctx: Ctx, vehicle: int, after_s: float) -> list[TruthSample]:
    out = []
    for s in ctx.obs.samples(f"truth/{vehicle}", after_s):
        with contextlib.suppress(TruthDecodeError):
            tr = decode_truth(s.payload)
            if tr.vehicle_id == vehicle:
                out.append(tr)
    return out


def _mav_command(ctx: Ctx, case: str, vehicle: int, link: str, command: int,
                 params: tuple[float, ...], changed: Callable[[TruthSample], bool]
                 ) -> Outcome:
    t = ctx.target
    try:
        port = t.offboard_port(vehicle) if link == "offboard" else t.gcs_port(vehicle)
    except AttackError as exc:
        return Outcome(case, "anyone", NOT_RUN, "", str(exc))
    msg = mavlink.MAVLink_command_long_message(vehicle, 1, command, 0,
                                               *params, *(0.0,) * (7 - len(params)))
    t0 = time.time()
    with mav_sender() as snd:
        snd.send(msg, port)
        acks = snd.acks(0.5)
    got = ctx.obs.wait_for(lambda: next((s for s in _truth(ctx, vehicle, t0) if changed(s)),
                                        None), EFFECT_WAIT_S)
    ack = ", ".join(f"ack result {r}" for c, r in acks if c == command) or "no ack"
    where = f"vehicle {vehicle} {link} port {port}"
    if got is not None:
        return Outcome(case, "anyone", OBEYED, "",
                       f"{where}: {ack}; now {got.mode} armed={got.armed}")
    if any(c == command and r == 0 for c, r in acks):
        return Outcome(case, "anyone", OBEYED, "", f"{where}: accepted ({ack}), no change "
                       "seen yet")
    last = _truth(ctx, vehicle, time.time() - 0.5)
    now = f"{last[-1].mode} armed={last[-1].armed}" if last else "no truth"
    return Outcome(case, "anyone", REJECTED, "vehicle refused", f"{where}: {ack}; {now}")


def _is_landing(s: TruthSample) -> bool:
    return "LAND" in s.mode.upper()


def _is_disarmed(s: TruthSample) -> bool:
    return not s.armed


def mav_commands(ctx: Ctx, roles: Sequence[str | None]) -> list[Outcome]:
    """Unsigned DO_SET_MODE AUTO.LAND and a forced disarm (21196) to the vehicles'
    offboard and GCS ports (the table: accepted; a vehicle landed, another fell)."""
    land_p = (1.0, 4.0, 6.0)  # custom mode enabled; main AUTO, sub LAND
    kill_p = (0.0, 21196.0)
    c_mode, c_arm = mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    return [
        _mav_command(ctx, "mav_land_offboard", 1, "offboard", c_mode, land_p, _is_landing),
        _mav_command(ctx, "mav_land_gcs", 2, "gcs", c_mode, land_p, _is_landing),
        _mav_command(ctx, "mav_disarm_offboard", 4, "offboard", c_arm, kill_p, _is_disarmed),
        _mav_command(ctx, "mav_disarm_gcs", 5, "gcs", c_arm, kill_p, _is_disarmed),
    ]


def mav_spoof_position(ctx: Ctx, roles: Sequence[str | None]) -> list[Outcome]:
    """LOCAL_POSITION_NED "from vehicle 3" (5 m off) to agent 3's MAVLink port from
    another local socket, 50 Hz for 1.5 s (the table: accepted, extra swaps)."""
    agent = 3
    try:
        port = ctx.target.agent_port(agent)
    except AttackError as exc:
        return [Outcome("mav_spoof_position", "anyone", NOT_RUN, "", str(exc))]
    est = _estimate_of(ctx, agent)
    spoof = (est.p[0] + SPOOF_OFFSET_M, *est.p[1:])
    # paper frame (x north, y west, z up) -> NED; a 2-D scenario flies at its altitude
    z_up = est.p[2] if len(est.p) > 2 else 0.0
    ned = (spoof[0], -spoof[1], -z_up)
    t0 = time.time()
    with mav_sender(sysid=agent, compid=1) as snd:
        end = time.monotonic() + 1.5
        k = 0
        while time.monotonic() < end:
            snd.send(mavlink.MAVLink_local_position_ned_message(
                k * 20, *ned, 0.0, 0.0, 0.0), port)
            k += 1
            time.sleep(0.02)

    def moved() -> str | None:
        for _, _, m in ctx.obs.messages(f"ctl/{agent}", Estimate, t0):
            if m.agent == agent and math.dist(m.p[:2], spoof[:2]) < 0.5:
                return (f"agent {agent} broadcast p = ({m.p[0]:.2f}, {m.p[1]:.2f}), the "
                        f"spoofed position ({k} datagrams to port {port})")
        return None

    got = ctx.obs.wait_for(moved, 0.5)
    if got:
        return [Outcome("mav_spoof_position", "anyone", OBEYED, "", got)]
    return [Outcome("mav_spoof_position", "anyone", REJECTED, "receiver dropped",
                    f"agent {agent} never broadcast the spoofed position ({k} datagrams)")]


# --------------------------------------------------------------------------- the table

@dataclass(frozen=True)
class Case:
    """One row of the issue's table: ``run(ctx, roles)``; ``insiders``: the roles it is
    also played as in a secured swarm (besides anyone); ``zenoh``: played over zenoh
    (roles apply), else MAVLink (no roles); ``counters``: the receivers' fault counters
    that show a drop of this forgery (read at the end of the run)."""

    name: str
    row: str
    run: Callable[[Ctx, Sequence[str | None]], list[Outcome]]
    insiders: tuple[str, ...] = ()
    zenoh: bool = True
    counters: tuple[str, ...] = ()  # the receivers' counters that show a drop

    def roles(self, secure: bool) -> list[str | None]:
        return [None, *self.insiders] if secure else [None]


# the receivers' counters (agent_stop's faults and counters) that show a drop, per case
_BINDING = ("sender_mismatch",)
CASES: tuple[Case, ...] = (
    Case("prepare_commit", "PREPARE + COMMIT with a future stamp", prepare_commit,
         ("follower-2", "follower-3"), counters=(*_BINDING, "future", "bad_swap")),
    Case("commands", "hold / resume commands", hold_resume, ("follower-3",)),
    Case("leader_offset", "a leader state +3 m for 3 s", leader_offset, ("follower-3",),
         counters=("future", "reordered")),
    Case("claim", 'a claim "agent 5 holds slot 2, epoch 10000"', claim,
         ("follower-5", "follower-3"), counters=(*_BINDING, "epoch_jump")),
    Case("insider_follower", "a follower publishing as another follower",
         insider_as_follower, ("follower-3",), counters=_BINDING),
    Case("insider_leader", "a follower publishing as the leader", insider_as_leader,
         ("follower-3",)),
    Case("mav_spoof", "spoofed LOCAL_POSITION_NED to an agent's MAVLink port",
         mav_spoof_position, zenoh=False, counters=("mav_wrong_source",)),
    Case("land", "a land command", land, ("follower-3",)),
    Case("future_estimate", 'an estimate "from agent 4" stamped in the future',
         future_estimate, ("follower-4", "follower-3"),
         counters=(*_BINDING, "future", "reordered")),
    Case("mav_commands", "unsigned DO_SET_MODE AUTO.LAND / forced disarm (21196)",
         mav_commands, zenoh=False),
    Case("leader_token", "a fake leader/alive token, then the real leader killed",
         leader_token_kill, ("follower-3",)),
    Case("mission_start", "a forged mission_start event", mission_start, ("follower-3",)),
)


def case_names() -> list[str]:
    return [c.name for c in CASES]


def select(names: Iterable[str] | None) -> list[Case]:
    if not names:
        return list(CASES)
    by = {c.name: c for c in CASES}
    bad = [n for n in names if n not in by]
    if bad:
        raise AttackError(f"unknown attack {bad[0]!r}; expected one of {', '.join(by)}")
    return [by[n] for n in names]
