"""The field adapter of the two-phase swap protocol (agent/core/swap_protocol.py).

It converts between the wire (gscommon.wire ``Estimate`` / ``Swap``) and the protocol's
``Broadcast`` / messages, feeds the state machine, and turns its actions into outgoing
messages and events. The machine keeps its claims in the follower core's slot view
(agent/core/slots.py), so its slot changes are the core's. No decisions here.
Protocol time is the wall clock in seconds, the clock estimate stamps use.

Two things the field needs and the lockstep simulator does not, both output-side only (the
machine's decisions are unchanged):

* **Retransmissions back off** (:class:`Backoff`): the machine re-sends a PREPARE, a
  decision and a QUERY every ``retransmit_s`` / ``query_period_s`` until answered. When
  hops are slower than that period (a saturated 2-core machine at N = 14: 100 ms-1.5 s),
  every slow transaction multiplied its traffic (an aborted one sent ~500 messages in a
  measured run) and the queues it filled made the next hops slower still. A repeat of the
  same message to the same agent from a *timer* (``on_tick``) goes out only after 1, 2, 4,
  ... times ``retransmit_s`` (at most ``retransmit_max_s``) since the last copy that went
  out; first sends and answers to a message are never held back. Retransmissions only
  serve liveness (a message may be lost anyway), so holding some back cannot break safety.
* **Sends before reports**: the machine's sends go out before the events that report its
  step (``slot_change``, ``swap``, ...), which cost a log line and a publish each; the
  ``swap_initiate`` event is the exception, emitted before its PREPAREs, so that the
  benches' initiation stamp is not moved later by the sends.

What the wire layer cannot check is checked here, before the machine sees a message: the
protocol message's own sender (``src``; a PREPARE's and a decision's initiator) must be the
Swap's ``src``, which the inbox has bound to the key (``sender_mismatch``), and a PREPARE
stamped more than two control periods + 20 ms in our future is dropped (``future``) —
kept, it would pass the vote's age check for as long as the forger likes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.core.swap_messages import (
    Broadcast,
    Decision,
    Prepare,
    ProtocolError,
    TxnId,
    message_from_dict,
)
from agent.core.swap_protocol import (
    Action,
    Committed,
    Event,
    LocalView,
    Moved,
    Phase,
    Send,
    SlotChange,
    SwapAgent,
    SwapConfig,
    SwapTimers,
)
from agent.core.swap_select import Candidate, may_initiate
from agent.follower import FollowerCore
from gscommon.binding import FaultGate, max_ahead_us
from gscommon.ids import AgentId
from gscommon.kinds import EventKind, swap_event_kind
from gscommon.wire import Estimate, Swap

__all__ = ["Backoff", "SwapAdapter", "broadcast_of"]

_PRUNE_AFTER_S = 3.0  # a (dest, message) not sent for this long is forgotten (ack_timeout 1.5)


@dataclass
class Backoff:
    """Spacing of timer-driven repeats of one message to one agent: after a copy goes out,
    the next may go ``base_s`` later, then 2, 4, ... times that, at most ``max_s``
    (exponential backoff, as TCP's and CoAP's retransmission timers do). ``held`` counts
    the repeats held back."""

    base_s: float
    max_s: float
    held: int = 0
    _last: dict[tuple[int, Any], tuple[float, float]] = field(
        default_factory=dict)  # (dest, message) -> (when the last copy went out, interval)

    def __post_init__(self) -> None:
        if not 0 < self.base_s <= self.max_s:
            raise ValueError(f"backoff: need 0 < base_s <= max_s, got base_s={self.base_s}, "
                             f"max_s={self.max_s}")

    def allow(self, t: float, dest: int, msg: Any, repeat: bool) -> bool:
        """Whether ``msg`` may go to ``dest`` at ``t``; ``repeat``: the machine's timer
        re-sends it (a first send or an answer always goes)."""
        key = (dest, msg)
        last = self._last.get(key)
        if last is None:
            self._last[key] = (t, self.base_s)
            if len(self._last) > 256:
                self._prune(t)
            return True
        sent, gap = last
        if repeat and t < sent + gap - 1e-9:
            self.held += 1
            return False
        self._last[key] = (t, min(2 * gap, self.max_s) if repeat else gap)
        return True

    def _prune(self, t: float) -> None:
        for k in [k for k, (sent, _) in self._last.items() if t - sent > _PRUNE_AFTER_S]:
            del self._last[k]


def _movers_last(send: Send) -> bool:
    """Sort key of a step's sends: the movers' copies of a PREPARE or decision first (the
    partner's COMMIT is what commit latency waits for; its re-evaluation is the slowest
    vote), the members' after; otherwise the machine's order (the sort is stable)."""
    msg = send.msg
    if isinstance(msg, Prepare):
        return send.dest not in msg.partners()
    if isinstance(msg, Decision):
        return send.dest != msg.partner and all(send.dest != m.agent for m in msg.cycle)
    return False


def broadcast_of(msg: Estimate, dim: int) -> Broadcast:
    """The protocol's view of an estimate broadcast (1-based ids on the wire)."""
    lock = None if msg.lock is None else TxnId(msg.lock[0] - 1, msg.lock[1])
    return Broadcast(msg.agent - 1, msg.t_us * 1e-6, msg.slot, msg.epoch, lock,
                     np.asarray(msg.p), np.asarray(msg.v), np.asarray(msg.est).reshape(3, dim),
                     frozenset(a - 1 for a in msg.hears))


@dataclass
class SwapAdapter:
    """Feeds the state machine from estimates. An estimate reaches the machine
    (``on_broadcast``) when its claim or lock (slot, epoch, lock) or this agent's own claim
    differ from what they were when that sender was last fed, whenever the machine is inside
    a transaction or waits for a late commit, and otherwise once per ``feed_period_s`` per
    sender. While idle the machine uses a broadcast only for those fields (claims and the
    two-claims-one-slot report), so the ``ctl/<id>`` copies at the control rate, which
    repeat the same claim, need not reach it. The newest estimate of every sender is kept
    and converted to a ``Broadcast`` only when a view is built (an assignment instant, a
    swap message): Algorithm 1 still reads the freshest state."""

    core: FollowerCore
    send: Callable[[int, Swap, bool], None]  # (dest id 1-based, message, reliable)
    emit: Callable[..., None]  # event(kind, **data)
    timers: SwapTimers = field(default_factory=SwapTimers)
    feed_period_s: float = 0.0  # 0: every estimate reaches the machine
    retransmit_max_s: float | None = None  # timer repeats back off up to this; None: no backoff
    errors: int = 0
    swaps: int = 0
    _broadcasts: dict[int, Broadcast] = field(default_factory=dict)  # index -> converted
    _latest: dict[int, Estimate] = field(default_factory=dict)  # index -> newest accepted
    _fed: dict[int, tuple[Any, ...]] = field(
        default_factory=dict)  # index -> (slot, epoch, lock, own slot, own epoch) when fed
    _fed_t: dict[int, float] = field(default_factory=dict)  # index -> when fed

    def __post_init__(self) -> None:
        core = self.core
        cfg = SwapConfig.of(core.scenario, timers=self.timers)
        self.sm = SwapAgent(core.agent_id - 1, core.slot, cfg, core.epoch, slots=core.slots)
        self._ahead_s = max_ahead_us(core.control_dt_s) * 1e-6
        self._gate = FaultGate(1.0)
        self.backoff = (None if self.retransmit_max_s is None
                        else Backoff(self.timers.retransmit_s, self.retransmit_max_s))

    @property
    def lock(self) -> tuple[int, int] | None:
        txn = self.sm.lock
        return None if txn is None else (txn.initiator + 1, txn.seq)

    def _broadcast(self, index: int, msg: Estimate) -> Broadcast:
        b = self._broadcasts.get(index)
        if b is None or b.t_s != msg.t_us * 1e-6:
            b = self._broadcasts[index] = broadcast_of(msg, self.core.scenario.dim)
        return b

    def view(self, t_s: float, p: Sequence[float], v: Sequence[float]) -> LocalView:
        est = self.core.est if self.core.est is not None else np.zeros((3, self.core.scenario.dim))
        lim = self.timers.stale_after_s + self.core.control_dt_s
        fresh = tuple(self._broadcast(i, m) for i, m in self._latest.items()
                      if t_s - m.t_us * 1e-6 <= lim)
        return LocalView(self.core.agent_id - 1, np.asarray(p, dtype=float),
                         np.asarray(v, dtype=float), est, fresh)

    def may_initiate(self, t_s: float, p: Sequence[float], v: Sequence[float]) -> bool:
        """Whether an assignment instant can lead anywhere (see swap_select.may_initiate):
        an idle machine and some pair with an agent that hears this one and is heard by it
        (fresh, as the machine's own view filters them) that may improve. Asked from the
        newest estimates directly, so that the common answer, no, needs no view."""
        sm = self.sm
        est = self.core.est_flat
        if sm.phase is not Phase.IDLE or not sm.available:
            return False  # on_instant does nothing outside IDLE, nor when unavailable
        if est is None or sm.may_move():
            return True  # a vacant slot or a beaten claim: a move (or no_vacant_slot) may follow
        me = self.core.agent_id
        lim = self.timers.stale_after_s
        partners = []
        for i, m in self._latest.items():
            if t_s - m.t_us * 1e-6 > lim or me not in m.hears:
                continue
            c = sm.claim_of(i)
            slot = m.slot if c is None or m.epoch > c[1] else c[0]
            partners.append(Candidate(i, slot, m.p, m.v, m.est))
        return may_initiate(Candidate(me - 1, sm.slot, p, v, est), partners, sm.cfg)

    # ------------------------------------------------------------------ inputs
    def on_estimate(self, t_s: float, msg: Estimate, feed: bool = True) -> None:
        """An estimate the follower core accepted (in range, known agent); kept for the next
        view, and fed to the machine unless ``feed`` is False (while this agent joins: it
        holds no slot, so a claim on the slot it started with is no conflict)."""
        i = msg.agent - 1
        self._latest[i] = msg
        sm = self.sm
        sm.heard(t_s, i)  # every estimate: a silence tells a partition from a grounded vehicle
        if not feed:
            return
        key = (msg.slot, msg.epoch, msg.lock, sm.slot, sm.epoch)
        if (self.feed_period_s > 0 and sm.phase is Phase.IDLE and not sm.has_timed_out
                and self._fed.get(i) == key and t_s - self._fed_t[i] < self.feed_period_s):
            return
        self._fed[i] = key
        self._fed_t[i] = t_s
        self._apply(sm.on_broadcast(t_s, self._broadcast(i, msg)), t_s)

    def forget(self, agent_id: int) -> None:
        """``agent_id``'s process is gone: drop its samples, its claim and its transaction
        numbering (``SwapAgent.forget``)."""
        for d in (self._broadcasts, self._latest, self._fed, self._fed_t):
            d.pop(agent_id - 1, None)
        self.sm.forget(agent_id - 1)

    def on_swap(self, t_s: float, msg: Swap,
                view: LocalView | Callable[[], LocalView]) -> None:
        """A swap message addressed to this agent. ``view``: the local view, or a callable
        that builds it, called only for a PREPARE: the vote is the only handler that reads a
        view (``evaluate_prepare``; the machine keeps the last one given, and its other
        message handlers and timers never read it), and building one converts every fresh
        neighbour's estimate — at the initiator once per vote, at the partner before it
        applies the COMMIT, both on the commit's critical path."""
        try:
            pm = message_from_dict(msg.body)
        except ProtocolError as exc:
            self.errors += 1
            if self.errors <= 5:
                self.emit(EventKind.FAULT, what="bad swap message", detail=str(exc)[:120])
            return
        faults = self.core.faults
        if pm.src != msg.src - 1:  # speaks for another agent than the one its key names
            faults["sender_mismatch"] += 1
            if self._gate.allow(msg.src, t_s):
                self.emit(EventKind.FAULT, what="sender mismatch",
                          detail=f"swap {type(pm).__name__.lower()} from {msg.src} names "
                                 f"{pm.src + 1} as sender")
            return
        if isinstance(pm, Prepare) and pm.t_s - t_s > self._ahead_s:
            faults["future"] += 1
            return
        if isinstance(pm, Prepare):
            self._apply(self.sm.on_message(t_s, pm, view if isinstance(view, LocalView)
                                           else view()), t_s)
        else:
            self._apply(self.sm.on_message(t_s, pm), t_s)

    def on_tick(self, t_s: float, view: LocalView | None, instant: bool) -> None:
        """Timers every tick; Algorithm 1 at an instant (``view`` required then)."""
        if instant:
            assert view is not None
            self._apply(self.sm.on_instant(t_s, view), t_s)
        self._apply(self.sm.on_tick(t_s, view), t_s, timer=True)

    # ------------------------------------------------------------------ outputs
    def _apply(self, actions: list[Action], t_s: float, timer: bool = False) -> None:
        """Carry out the machine's actions: the initiation's event, then every send, then
        the other reports (module docstring); ``timer``: they come from ``on_tick``, so a
        send that repeats an earlier one is a retransmission (:class:`Backoff`)."""
        for a in actions:
            if isinstance(a, Event) and a.kind == "initiate":
                self._report(a)
        bodies: dict[int, dict[str, Any]] = {}  # one PREPARE / decision goes to every voter
        for a in sorted((a for a in actions if isinstance(a, Send)), key=_movers_last):
            if self.backoff is not None and not self.backoff.allow(t_s, a.dest, a.msg, timer):
                continue
            body = bodies.get(id(a.msg))
            if body is None:
                body = bodies[id(a.msg)] = a.msg.to_dict()
            dest = AgentId(a.dest + 1)
            self.send(dest, Swap(AgentId(self.core.agent_id), dest, body), a.reliable)
        for a in actions:
            if not isinstance(a, Send) and not (isinstance(a, Event) and a.kind == "initiate"):
                self._report(a)

    def _report(self, a: Action) -> None:
        """The event (or record) an action reports."""
        if isinstance(a, SlotChange):
            self.emit(EventKind.SLOT_CHANGE, txn=str(a.txn), old_slot=a.old_slot + 1,
                      new_slot=a.new_slot + 1, epoch=a.epoch)
        elif isinstance(a, Committed):
            self.swaps += 1
            rec = a.record.as_dict()
            rec["t_wall"] = rec["t"]
            rec["t"] = round(self.core.mission_t_s, 4)  # mission clock, as in the sim
            rec["txn"] = str(a.txn)
            self.emit(EventKind.SWAP, **rec)
        elif isinstance(a, Moved):
            data = a.as_dict()
            data["t_wall"] = data["t"]
            data["t"] = round(self.core.mission_t_s, 4)
            self.emit(EventKind.SLOT_MOVE, **data)
        elif isinstance(a, Event):
            self.emit(swap_event_kind(a.kind), txn=str(a.txn) if a.txn else None,
                      detail=a.detail[:200])
