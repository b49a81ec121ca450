"""The campaign's pieces that need no swarm: the MAVLink relay of the partition case (real
UDP sockets on loopback), the forged-sample check and the soak's summary table."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest

from ground.faults.cases import FORGED_REORDER_LIMIT, receivers_keep_the_sender
from ground.faults.invariants import Fault
from ground.faults.netns import UdpRelay
from ground.launch.processes import free_udp_offset
from ground.recording.reader import Recording
from gscommon.wire import Event


def _udp(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(2.0)
    return s


def test_the_relay_carries_datagrams_both_ways_with_the_plants_ports():
    off = free_udp_offset(1)
    agent_port, plant_port = 14540 + off, 14580 + off
    plant = _udp(plant_port)
    agent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    agent.settimeout(2.0)
    # the follower's namespace address is 127.0.0.2 here (loopback answers all of 127/8)
    agent.bind(("127.0.0.2", agent_port))
    with UdpRelay([(agent_port, plant_port, "127.0.0.1", "127.0.0.2")]):
        plant.sendto(b"heartbeat", ("127.0.0.1", agent_port))  # where the plant sends
        data, relay_addr = agent.recvfrom(100)
        assert data == b"heartbeat"
        agent.sendto(b"setpoint", relay_addr)  # udpin answers the sender
        data, src = plant.recvfrom(100)
        assert data == b"setpoint" and src == ("127.0.0.1", agent_port)
    for s in (plant, agent):
        s.close()
    time.sleep(0.05)
    _udp(agent_port).close()  # the relay released the port


def _stop(agent: int, reordered: int) -> tuple[int, Event]:
    return 0, Event(agent, 0, "agent_stop", {"faults": {"reordered": reordered}})


def test_a_forged_sample_that_poisons_a_stream_is_reported():
    fault = Fault("one future-stamped sample", 3.0, 3.0)
    rec = Recording(Path("x.mcap"))
    rec.events = [_stop(1, 2), _stop(2, 900), _stop(3, FORGED_REORDER_LIMIT)]
    assert receivers_keep_the_sender(rec, fault) == []  # agent 2 is the forged sender
    rec.events.append(_stop(4, 640))
    assert receivers_keep_the_sender(rec, fault) == [
        "agent 4 dropped 640 samples as 'reordered' after one forged sample of agent 2 "
        f"(limit {FORGED_REORDER_LIMIT})"]
    rec.events = []
    assert receivers_keep_the_sender(rec, fault)[0].startswith("no agent_stop event")


def test_a_fault_moves_onto_the_recordings_clock():
    """The harness times a fault by the leader's stamps; the recording's clock is later by
    the recorder's delivery latency: the fault moves by the difference."""
    import numpy as np

    from ground.faults.harness import on_recording_clock
    from ground.recording.reader import LeaderSeries

    rec = Recording(Path("x.mcap"))
    t = np.arange(0.0, 5.0, 0.1)
    # received 40 ms after stamping; stamped at wall = 1000 + mission t
    rec.leader = LeaderSeries(((1000.04 + t) * 1e9).astype(np.int64), t, 1000.0 + t,
                              np.ones(len(t), dtype=bool), np.zeros((len(t), 2)),
                              np.zeros((len(t), 2)), np.zeros((len(t), 2)))
    f = on_recording_clock(Fault("x", 3.0, 4.0), 1000.0, rec)
    assert (f.t0_s, f.t1_s) == (pytest.approx(2.96), pytest.approx(3.96))
    assert on_recording_clock(Fault("x", 3.0, 4.0), None, rec).t0_s == 3.0


def test_the_hit_transactions_outcome_is_described():
    from ground.faults.cases import txn_outcome

    fault = Fault("kill follower 1 mid-PREPARE (txn 1.1)", 0.1, 0.1, (1,))
    rec = Recording(Path("x.mcap"))
    rec.events = [(0, Event(1, 0, "swap_initiate", {"txn": "1.1"})),
                  (0, Event(4, 0, "swap_in_doubt_timeout", {"txn": "1.1"}))]
    assert txn_outcome(rec, fault) == [
        "txn 1.1: no commit recorded (the kill landed before COMMIT)",
        "txn 1.1: timeouts/aborts at agents [4]"]
    rec.events = [(0, Event(4, 0, "slot_change", {"txn": "1.1"})),
                  (0, Event(2, 0, "swap_applied", {"txn": "1.1"})),
                  (0, Event(3, 0, "swap_applied", {"txn": "1.2"}))]
    assert txn_outcome(rec, fault) == ["txn 1.1: committed by agents [2, 4]"]
