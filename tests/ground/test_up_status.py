"""``goalswap up``'s status line and its stop's port check (ground/launch/up.py,
ground/launch/processes.py), pure: no swarm, a watch stand-in fed recorded telemetry."""

from __future__ import annotations

import os
import socket
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from ground.launch import up
from ground.launch.processes import port_owners
from gscommon.plant_stats import PlantStats
from gscommon.wire import Telemetry

OFF = "offboard armed=True mode=6.0"


def _tel(agent: int, t_us: int) -> Telemetry:
    return Telemetry(agent, t_us, 0, 0, 0.0, 0.0, 0.0, 0.0, (), 100.0, 0.0, 0.0, 0.0, OFF,
                     True)


class _Watch:
    def __init__(self) -> None:
        self.telemetry: dict[int, Telemetry] = {}
        self.events: list[Any] = []
        self.t = 1.0

    def drain(self) -> None:
        pass

    def mission_time_s(self) -> float:
        return self.t


def _sup(tmp_path: Path) -> up.Supervisor:
    sup = up.Supervisor(SimpleNamespace(run_dir=tmp_path))  # type: ignore[arg-type]
    return sup


def test_a_child_restarted_by_hand_is_shown_alive_and_its_plant_is_not_behind(tmp_path):
    """kill -9 of agent3 and of the plant, each restarted with its own command line: the
    status line kept `dead: agent3,plant` and `PLANT BEHIND` to the end while the monitor
    showed 5/5 alive."""
    sc = SimpleNamespace(n_agents=5, control=SimpleNamespace(rate_hz=100.0))
    sup, watch = _sup(tmp_path), _Watch()
    flight = up._Flight(sup, watch, sc, up._Stop(), 60.0, 30.0, False)  # type: ignore[arg-type]
    flight.mission_started = True
    watch.telemetry = {i: _tel(i, 1) for i in range(1, 6)}
    for t in range(1, 28):
        sup.check_plant(PlantStats(float(t), t * 1000, 1.0, 0, 0.0, 0))
    flight._observe([], 1.0)
    sup.deaths["agent3"] = -9
    flight._observe(["agent3"], 4.0)
    assert "dead: agent3" in up._status_line(watch, sc, sup)
    watch.telemetry[3] = _tel(3, 99)  # the restarted agent3 reports
    flight._observe([], 6.0)
    sup.deaths["plant"] = -9
    sup.plant_restarts_at_death = sup.plant.restarts
    flight._observe(["plant"], 27.0)
    assert "dead: plant, restarted outside up: agent3" in up._status_line(watch, sc, sup)
    sup.check_plant(PlantStats(1.0, 500, 0.5, 1, 27.2, 0))  # the new plant: caught up once
    flight._observe([], 28.0)
    line = up._status_line(watch, sc, sup)
    assert "dead:" not in line and "PLANT BEHIND" not in line
    assert line.endswith("restarted outside up: agent3,plant")
    assert "(restarted outside up: agent3, plant)" in up._procs_line(sup, 60.0)


def test_port_owners_names_the_process_that_holds_a_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u, socket.socket() as t:
        u.bind(("127.0.0.1", 0))
        t.bind(("127.0.0.1", 0))
        t.listen()
        up_, tp = u.getsockname()[1], t.getsockname()[1]
        owners = port_owners([(up_, True), (tp, False)])
        assert owners[up_][0] == os.getpid() and owners[tp][0] == os.getpid()
        assert "python" in owners[up_][1] or "pytest" in owners[up_][1]
    assert port_owners([(up_, True)]) == {}  # closed: nobody holds it
