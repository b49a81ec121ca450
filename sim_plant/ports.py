"""The plant's UDP port layout (PX4 SITL's conventions) and the ``--vehicles`` list syntax:
what a deployment tool needs to know about a plant without starting one."""

from __future__ import annotations

from dataclasses import dataclass, replace

from sim_plant.errors import PlantConfigError

__all__ = ["PortConfig", "check_port_layout", "max_vehicles", "parse_vehicle_ids"]


@dataclass(frozen=True)
class PortConfig:
    """PX4 SITL conventions; instance i uses base + i (the GCS remote port is shared)."""

    host: str = "127.0.0.1"
    offboard_local: int = 14580
    offboard_remote: int = 14540
    gcs_local: int = 18570
    gcs_remote: int = 14550

    def shifted(self, offset: int) -> PortConfig:
        """All four bases moved by ``offset`` (tests use 24000+ style ranges)."""
        return replace(self, offboard_local=self.offboard_local + offset,
                       offboard_remote=self.offboard_remote + offset,
                       gcs_local=self.gcs_local + offset, gcs_remote=self.gcs_remote + offset)



def check_port_layout(ports: PortConfig, vehicle_ids: tuple[int, ...], gcs: bool) -> None:
    """Refuse a layout where a vehicle would send to another hosted link's local port.

    PX4's convention (local 14580+i, remote 14540+i) collides from instance 40 on: vehicle
    i + 40 would send its telemetry to vehicle i's own socket."""
    local: dict[int, str] = {}
    for vid in vehicle_ids:
        inst = vid - 1
        pairs = [("offboard", ports.offboard_local + inst)]
        if gcs:
            pairs.append(("gcs", ports.gcs_local + inst))
        for kind, port in pairs:
            if port in local:
                raise PlantConfigError(f"port {port} would be used twice ({local[port]} and "
                                       f"{kind} link of vehicle {vid}); move a base port")
            local[port] = f"{kind} link of vehicle {vid}"
    for vid in vehicle_ids:
        inst = vid - 1
        remotes = [ports.offboard_remote + inst] + ([ports.gcs_remote] if gcs else [])
        for port in remotes:
            if port in local:
                raise PlantConfigError(
                    f"vehicle {vid} would send to UDP {port}, which is the plant's own "
                    f"{local[port]} (PX4's 14540+i / 14580+i convention collides beyond 40 "
                    f"instances); pass e.g. --offboard-remote-port 20540")


def max_vehicles(ports: PortConfig, gcs: bool, limit: int = 65535) -> int:
    """The most vehicles 1..n one plant hosts on ``ports`` (:func:`check_port_layout`
    accepts them; 40 on PX4 SITL's ports, whatever the offset), at most ``limit``. What a
    launcher checks before it starts a plant."""
    n = 0
    while n < limit:
        try:
            check_port_layout(ports, tuple(range(1, n + 2)), gcs)
        except PlantConfigError:
            return n
        n += 1
    return n


def parse_vehicle_ids(text: str) -> tuple[int, ...]:
    """'1,2,5-7' -> (1, 2, 5, 6, 7); raise :class:`PlantConfigError` on anything else."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                lo, hi = (int(x) for x in part.split("-", 1))
                out.extend(range(lo, hi + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise PlantConfigError(f"--vehicles: expected ids like 1,2,5-7, found {text!r}") \
                from None
    return tuple(out)

