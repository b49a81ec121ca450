"""Sender binding: does a payload's claimed sender match the key it arrived on? (issue 11)

Every per-agent key ends in its sender's id (gscommon/keys.py) and the router's access
control lets only that agent's authenticated session put there. A payload still names its
sender itself (``Estimate.agent``, ``Telemetry.agent``, ``Event.agent``, ``CommandAck.agent``,
``Swap.src``/``Swap.dst``); a receiver that believed the payload rather than the key would let
any insider speak for another agent. :func:`sender_mismatch` compares the two, and every
receiver (agent inbox, leader, monitor, ``goalswap command``, the recording reader) drops and
counts a mismatch.

The rule per key (relative to ``gs/<swarm>/``):

| key | payload | must hold |
|---|---|---|
| ``est/<cell>/<a>``, ``ctl/<a>`` | Estimate | ``agent == a`` |
| ``telemetry/<a>`` | Telemetry | ``agent == a`` |
| ``events/<a>`` | Event | ``agent == a`` |
| ``events/leader``, ``events/plant`` | Event | ``agent == 0`` (the leader and the plant) |
| ``ack/<a>`` | CommandAck | ``agent == a`` |
| ``swap/<dest>/<src>`` | Swap | ``src == src`` and ``dst == dest`` |

Keys of other kinds carry no sender (``leader/state``, ``cmd``: the access control binds them
to one role) and a payload of another type on these keys is the caller's ``wrong_kind``.

Also here, pure and shared by those receivers: the future-stamp rule (:func:`max_ahead_us`,
the follower's rule for estimates since issue 10) and :class:`FaultGate`, which lets one
report per sender through per period (a forging insider must not flood the event log).
Pure: no clock, no I/O.
"""

from __future__ import annotations

from gscommon.keys import agent_of_key
from gscommon.wire import CommandAck, Estimate, Event, Swap, Telemetry

__all__ = ["AHEAD_SLACK_US", "COMMAND_AHEAD_US", "FaultGate", "is_future", "max_ahead_us",
           "sender_mismatch"]

# the slack of the future-stamp rule beyond two periods: a receiver's tick reads its clock
# before it polls, and a loaded field run saw samples 2-3 periods "ahead" (agent/follower.py)
AHEAD_SLACK_US = 20_000
_ROLE_EVENTS = frozenset({"leader", "plant"})


def max_ahead_us(period_s: float) -> int:
    """How far ahead of the receiver's clock a stamp may be: two periods of the stream plus
    :data:`AHEAD_SLACK_US` (the rule of issue 10, agent/follower.py)."""
    return 2 * int(round(period_s * 1e6)) + AHEAD_SLACK_US


# commands are not periodic: their stamp (the sequence number, the ground's wall clock) may
# lie as far ahead as a 20 Hz stream's (hosts share NTP time; a loaded one reads it late)
COMMAND_AHEAD_US = max_ahead_us(0.05)


def is_future(stamp_us: int, now_us: int, ahead_us: int) -> bool:
    """Whether ``stamp_us`` lies more than ``ahead_us`` ahead of ``now_us`` (same clock):
    such a message is dropped before any ordering decision (kept as the newest, it would
    make every later real message look old)."""
    return stamp_us - now_us > ahead_us


def _id(seg: str) -> int | None:
    """The agent id one key segment names (None: not an id): :func:`agent_of_key`'s rule."""
    return agent_of_key(seg)


def sender_mismatch(root: str, key: str, msg: object) -> str | None:
    """Why ``msg``, received on ``key`` (full key, under ``root`` = ``gs/<swarm>``), does
    not come from the sender its key names — or None when it does, or when the key binds no
    sender for that payload type. The reason names both sides (no payload text)."""
    if not key.startswith(root + "/"):
        return None
    seg = key[len(root) + 1:].split("/")
    head, tail = seg[0], seg[-1]
    if isinstance(msg, Estimate) and ((head == "est" and len(seg) == 3)
                                      or (head == "ctl" and len(seg) == 2)):
        return _agent_mismatch("estimate", tail, msg.agent)
    if isinstance(msg, Telemetry) and head == "telemetry" and len(seg) == 2:
        return _agent_mismatch("telemetry", tail, msg.agent)
    if isinstance(msg, CommandAck) and head == "ack" and len(seg) == 2:
        return _agent_mismatch("ack", tail, msg.agent)
    if isinstance(msg, Event) and head == "events" and len(seg) == 2:
        if tail in _ROLE_EVENTS:
            return None if msg.agent == 0 else (
                f"event on events/{tail} claims agent {msg.agent}, expected 0 ({tail})")
        return _agent_mismatch("event", tail, msg.agent)
    if isinstance(msg, Swap) and head == "swap" and len(seg) == 3:
        dest, src = _id(seg[1]), _id(seg[2])
        if dest is None or src is None:
            return f"swap message on a key naming no agents (swap/{seg[1][:12]}/{seg[2][:12]})"
        if msg.src != src or msg.dst != dest:
            return (f"swap message {msg.src}->{msg.dst} on swap/{dest}/{src}, expected "
                    f"{src}->{dest}")
        return None
    return None


def _agent_mismatch(what: str, seg: str, agent: int) -> str | None:
    a = _id(seg)
    if a is None:
        return f"{what} on a key naming no agent ({seg[:12]!r})"
    return None if agent == a else f"{what} claims agent {agent} on the key of agent {a}"


class FaultGate:
    """At most one report per sender per ``period_s`` (the time is passed in). Holds at most
    ``max_senders`` senders (on an unauthenticated swarm the keys are anyone's: the table is
    cleared rather than grown without bound)."""

    def __init__(self, period_s: float = 1.0, max_senders: int = 1024) -> None:
        self.period_s = period_s
        self.max_senders = max_senders
        self._last: dict[object, float] = {}

    def allow(self, sender: object, t_s: float) -> bool:
        """True (and remembered) if ``sender`` was not reported within ``period_s``."""
        last = self._last.get(sender)
        if last is not None and t_s - last < self.period_s:
            return False
        if len(self._last) >= self.max_senders:
            self._last.clear()
        self._last[sender] = t_s
        return True
