"""Fixtures for the plant protocol tests: a real PlantServer thread on loopback ports
shifted by ``PORT_OFFSET`` (offboard 24580+i -> 24540+i, GCS 28570+i -> 24550)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator

os.environ["MAVLINK20"] = "1"

import pytest  # noqa: E402
from plant_client import Client  # noqa: E402

from gscommon.scenario import Scenario  # noqa: E402
from sim_plant.server import PlantOptions, PlantServer, PortConfig  # noqa: E402

PORT_OFFSET = 10000
PORTS = PortConfig().shifted(PORT_OFFSET)

PlantFactory = Callable[..., PlantServer]


@pytest.fixture
def make_plant() -> Iterator[PlantFactory]:
    servers: list[PlantServer] = []

    def factory(scenario: Scenario, **kw: object) -> PlantServer:
        kw.setdefault("ports", PORTS)
        srv = PlantServer(scenario, PlantOptions(**kw))  # type: ignore[arg-type]
        servers.append(srv)
        return srv.start()

    yield factory
    for s in servers:
        s.stop()


@pytest.fixture
def make_client() -> Iterator[Callable[..., Client]]:
    clients: list[Client] = []

    def factory(port: int = PORTS.offboard_remote, wait_first: bool = True,
                **kw: object) -> Client:
        """A client on ``port``; by default waits for the plant's first message so that the
        udpin connection knows where to send (as MAVSDK/MAVProxy do)."""
        c = Client(port, **kw)  # type: ignore[arg-type]
        clients.append(c)
        if wait_first:
            c.wait(["LOCAL_POSITION_NED", "HEARTBEAT", "ATTITUDE"], timeout_s=3.0)
        return c

    yield factory
    for c in clients:
        c.close()
