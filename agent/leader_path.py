"""A follower's hop count to the leader through the control graph's estimates (broadcast as
``Estimate.hops``; docs/swap-protocol.md, "Partitions and the leader path").

0 when the agent holds a leader-linked slot and hears the leader; else one more than the
smallest count broadcast by a control neighbour of its view whose fresh sample it holds
(those are the estimates eq. (2) runs on); -1 when there is none or the count reaches n (a
count that climbs with nothing under it: the anchor went, as distance-vector routing's count
to infinity). This is what a leader path means for eq. (2), measured where the slot view can
only guess: a view that missed a far claim (a healed partition's refill of the
leader-linked slot, which no agent in range of this one made) sees a vacant slot where a
holder flies; the neighbours' counts show the path. ``FollowerCore.leader_hops`` calls
:func:`leader_hops` once per tick.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Protocol

from gscommon.wire import Estimate

__all__ = ["HOPS_FRESH_US", "LEADER_HEARD_US", "leader_hops"]

# the leader's samples count as heard for this long after the newest arrived, a neighbour's
# hop count for this long after its sample arrived (ctl at the control rate, beacons at
# 20 Hz: several periods of either)
LEADER_HEARD_US = 500_000
HOPS_FRESH_US = 250_000


class _Sample(Protocol):
    msg: Estimate
    rx_us: int


def leader_hops(now_us: int, linked: bool, leader_rx_us: int | None,
                neighbours: Iterable[int], latest: Mapping[int, _Sample], n: int) -> int:
    """The hop count (module doc) at ``now_us`` [us] of an agent whose slot is leader-linked
    when ``linked``, whose newest leader sample arrived at ``leader_rx_us`` (None: never),
    whose control neighbours' ids are ``neighbours`` and whose newest sample of each agent
    (arrival ``rx_us`` [us]) is in ``latest``, in a swarm of ``n`` agents."""
    if linked and leader_rx_us is not None and now_us - leader_rx_us <= LEADER_HEARD_US:
        return 0
    best = n
    lim = now_us - HOPS_FRESH_US
    for j in neighbours:
        smp = latest.get(j)
        if smp is not None and smp.rx_us >= lim and 0 <= smp.msg.hops < best - 1:
            best = smp.msg.hops + 1
    return best if best < n else -1
