"""The two kinds of id in goalswap and the one place where they change base.

* :data:`AgentId` — a follower (and its vehicle): 1-based everywhere, inside the code, on
  the wire, in keys (``ctl/3``), logs, events and recordings. 0 is not an agent id; where a
  field admits 0 it means "the leader/plant" (``Event.agent``) or "every agent"
  (``Command.target``) and is a plain ``int``.
* :data:`SlotIndex` — a formation slot *inside* the code: 0-based, the row of the
  scenario's goal offsets and of its slot adjacency (``goals[slot]``). On the wire, in
  events, in recordings and on screen a slot is shown 1-based (slot id = index + 1):
  :func:`slot_id` / :func:`slot_index` convert, and only the codecs call them
  (``gscommon.wire`` for ``Estimate``/``Telemetry``, ``ground.recording.schemas`` for the
  JSON of a recording).

Both are ``typing.NewType`` over ``int``: free at run time, and mypy rejects a plain ``int``
(or the other kind of id) where a message field or codec signature asks for one.
"""

from __future__ import annotations

from typing import NewType

__all__ = ["AgentId", "SlotIndex", "slot_index", "slot_id"]

AgentId = NewType("AgentId", int)
SlotIndex = NewType("SlotIndex", int)


def slot_id(slot: SlotIndex) -> int:
    """The 1-based slot id a payload carries for the 0-based ``slot``."""
    return slot + 1


def slot_index(slot_id: int) -> SlotIndex:
    """The 0-based slot index for the 1-based slot id of a payload (validated by the caller:
    ``slot_id >= 1``)."""
    return SlotIndex(slot_id - 1)
