"""What ``goalswap up`` decides before it starts a process: the :class:`Plan` (ports, swarm
name, run directory, every child's command line) from the options and the scenario. Pure
but for probing which local ports are free; :class:`UpError` is up's one-line user error.

Limits are checked before any process starts (:func:`check_vehicle_limit`,
:func:`check_port_range`): the number of vehicles one plant can host on PX4 SITL's port
layout (``sim_plant.ports.check_port_layout``, which refuses more than 40), and every port
the plan derives in 1..65535. Of those, the ports the swarm binds on 127.0.0.1 (the router's
TCP port, the plant's 14580+o+i and 18570+o+i, the agents' 14540+o+i) are probed free; the
GCS remote port 14550+o is where QGroundControl listens, so ours never binds it and it is
not probed.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path

from ground.launch.agent_command import agent_command
from ground.launch.processes import free_tcp_port, free_udp_offset, port_bound, udp_range_free
from gscommon.errors import GoalswapError
from gscommon.scenario import Scenario, load_scenario
from sim_plant.ports import PortConfig, check_port_layout, max_vehicles

__all__ = ["DEFAULT_ROUTER_PORT", "Plan", "UpError", "check_port_range", "check_vehicle_limit",
           "make_plan"]

DEFAULT_ROUTER_PORT = 7447


class UpError(GoalswapError):
    """The swarm could not be started (a port, a process, a timeout)."""


@dataclass
class Plan:
    """Everything ``up`` decides before starting a process (kept pure for tests)."""

    scenario_path: str
    sc: Scenario
    run_dir: Path
    swarm: str
    router_port: int
    udp_offset: int
    gcs: bool
    no_ga: bool
    record: bool
    on_exit: str
    hover_altitude_m: float
    extra_agent_args: list[str] = field(default_factory=list)
    # the security profile every child runs with (None: --insecure, plain tcp, no ACL)
    secure_dir: Path | None = None
    listen_host: str = "127.0.0.1"  # where the router listens (clients dial 127.0.0.1)

    def policy_note(self) -> str | None:
        """What ``up`` says before it starts about the scenario's ``[assignment] policy``:
        with ``auction`` the followers run its mission-start auction while their vehicles
        hold, and the leader's clock waits for their common digest, then the online
        exchanges (docs/swap-protocol.md, "The mission-start auction in the field")."""
        a = self.sc.assignment
        if self.no_ga or not a.enabled or a.policy != "auction":
            return None
        return ("policy auction: the followers run its mission-start auction while their "
                "vehicles hold; the mission clock starts once they all agree on its result "
                "(at most 3 s after every vehicle is ready), then its online exchanges run "
                "(docs/swap-protocol.md, \"The mission-start auction in the field\")")

    @property
    def proto(self) -> str:
        return "tls" if self.secure_dir is not None else "tcp"

    @property
    def dial_host(self) -> str:
        """The address this machine's clients dial the router at."""
        wildcard = self.listen_host in ("0.0.0.0", "::")
        return "127.0.0.1" if wildcard else self.listen_host

    @property
    def endpoint(self) -> str:
        """Where this machine's clients dial the router."""
        host = f"[{self.dial_host}]" if ":" in self.dial_host else self.dial_host
        return f"{self.proto}/{host}:{self.router_port}"

    @property
    def listen_endpoint(self) -> str:
        host = f"[{self.listen_host}]" if ":" in self.listen_host else self.listen_host
        return f"{self.proto}/{host}:{self.router_port}"

    def secure_args(self) -> list[str]:
        return ["--secure", str(self.secure_dir)] if self.secure_dir is not None else []

    def commands(self) -> dict[str, list[str]]:
        """Process name -> ``goalswap`` arguments, in start order."""
        ep, s, sw, sec = self.endpoint, self.scenario_path, self.swarm, self.secure_args()
        cmds: dict[str, list[str]] = {"router": ["router", "--listen", self.listen_endpoint,
                                                 *sec]}
        plant = ["plant", s, "--port-offset", str(self.udp_offset), "--truth", sw,
                 "--zenoh-connect", ep, *sec]
        if not self.gcs:
            plant.append("--no-gcs")
        if self.sc.dim == 2:
            plant += ["--hover-altitude-m", f"{self.hover_altitude_m:g}"]
        cmds["plant"] = plant
        if self.record:
            cmds["recorder"] = ["record", "--out", str(self.run_dir / "recording.mcap"),
                                "--swarm", sw, "--zenoh", ep, "--scenario", s, *sec]
        cmds["leader"] = ["leader", s, "--swarm", sw, "--zenoh", ep, *sec,
                          *(["--no-auction"] if self.no_ga else [])]
        for i in range(1, self.sc.n_agents + 1):
            cmds[f"agent{i}"] = agent_command(
                s, i, sw, ep, f"udpin:127.0.0.1:{14540 + self.udp_offset + i - 1}",
                on_exit=self.on_exit, no_ga=self.no_ga, extra=self.extra_agent_args,
                secure=str(self.secure_dir) if self.secure_dir is not None else None)
        return cmds

    def ports(self) -> list[tuple[int, bool]]:
        """(port, udp) pairs this swarm binds on 127.0.0.1."""
        out = [(self.router_port, False)]
        n, o = self.sc.n_agents, self.udp_offset
        out += [(14540 + o + i, True) for i in range(n)]
        out += [(14580 + o + i, True) for i in range(n)]
        if self.gcs:
            out += [(18570 + o + i, True) for i in range(n)]
        return out

    def derived_ports(self) -> list[int]:
        """Every port number the plan uses: :meth:`ports` and the GCS remote port."""
        return [p for p, _ in self.ports()] + ([PortConfig().gcs_remote + self.udp_offset]
                                               if self.gcs else [])


def check_vehicle_limit(sc: Scenario, gcs: bool) -> None:
    """:class:`UpError` (one line) when the plant would refuse ``sc``'s vehicles."""
    try:
        check_port_layout(PortConfig(), tuple(range(1, sc.n_agents + 1)), gcs)
    except GoalswapError:
        raise UpError(f"{sc.source}: {sc.n_agents} followers, but one plant on PX4 SITL's "
                      f"ports hosts at most {max_vehicles(PortConfig(), gcs)} and goalswap up "
                      "starts one; "
                      "run the swarm by hand over several plants (goalswap plant --vehicles "
                      "with --offboard-remote-port, docs/plant.md)") from None


def check_port_range(plan: Plan) -> None:
    """:class:`UpError` unless every port ``plan`` derives is in 1..65535."""
    bad = sorted(p for p in plan.derived_ports() if not 1 <= p <= 65535)
    if bad:
        raise UpError(f"the ports for {plan.sc.n_agents} vehicles at UDP offset "
                      f"{plan.udp_offset} leave 1..65535 (e.g. {bad[-1]}); use a smaller "
                      "--port-offset")


def make_plan(args: argparse.Namespace) -> Plan:
    sc = load_scenario(args.scenario)
    check_vehicle_limit(sc, gcs=False)  # before probing ports, not after starting the plant
    if args.duration is not None and not args.duration > 0:
        raise UpError(f"--duration: expected a positive number of seconds (or inf), found "
                      f"{args.duration}")
    if args.router_port is not None:
        if not 1 <= args.router_port <= 65535:
            raise UpError(f"--router-port: expected a TCP port 1..65535, found "
                          f"{args.router_port}")
        if port_bound(args.router_port):
            raise UpError(f"--router-port {args.router_port}: 127.0.0.1:{args.router_port} is "
                          f"in use (another router or swarm?); pick another or omit the flag")
        router_port = args.router_port
    else:
        router_port = (DEFAULT_ROUTER_PORT if not port_bound(DEFAULT_ROUTER_PORT)
                       else free_tcp_port())
    n = sc.n_agents
    if args.port_offset is not None:
        if not 0 <= args.port_offset <= 65535 - 18570 - n:
            raise UpError(f"--port-offset: expected 0..{65535 - 18570 - n} for {n} vehicles, "
                          f"found {args.port_offset}")
        if not udp_range_free(args.port_offset, n, gcs=not args.no_gcs):
            raise UpError(f"--port-offset {args.port_offset}: some of the UDP ports "
                          f"14540/14580/18570+{args.port_offset}+i (i < {n}) are in use "
                          f"(a PX4 SITL or another swarm?); pick another offset or omit it")
        offset, gcs = args.port_offset, not args.no_gcs
    elif not args.no_gcs and udp_range_free(0, n, gcs=True):
        offset, gcs = 0, True
    else:
        try:
            offset, gcs = free_udp_offset(n, gcs=False), False
        except RuntimeError as exc:
            raise UpError(f"{n} vehicles: {exc}") from None
    swarm = args.swarm or "default"  # what monitor/command/record default to
    run_dir = Path(args.out) if args.out else Path("runs") / time.strftime(
        f"{sc.name}-%Y%m%d-%H%M%S")
    plan = Plan(args.scenario, sc, run_dir, swarm, router_port, offset, gcs, args.no_ga,
                not args.no_record, args.on_exit, args.hover_altitude_m,
                (["--no-safety"] if getattr(args, "no_safety", False) else [])
                + list(getattr(args, "agent_arg", None) or []))
    _security(plan, args)
    if gcs:
        check_vehicle_limit(sc, gcs=True)
    check_port_range(plan)
    return plan


def _security(plan: Plan, args: argparse.Namespace) -> None:
    """Where the router listens and the profile the children run with: ``--secure DIR``,
    else (unless ``--insecure``) a new one in RUN_DIR/secure, made by up before any child
    starts. A namespace without these options (a test's) plans an insecure run."""
    plan.listen_host = _listen_host(getattr(args, "listen", None))
    if getattr(args, "secure", None) is not None:
        plan.secure_dir = Path(args.secure)
    elif not getattr(args, "insecure", True):
        plan.secure_dir = plan.run_dir / "secure"


def _listen_host(text: str | None) -> str:
    """``--listen HOST``: an IP address the router binds (default 127.0.0.1: nothing off
    this machine can reach the swarm)."""
    import ipaddress

    if text is None:
        return "127.0.0.1"
    try:
        return str(ipaddress.ip_address(text.strip("[]")))
    except ValueError:
        raise UpError(f"--listen {text!r}: expected the IP address the router listens on "
                      "(e.g. 127.0.0.1, 0.0.0.0 for every interface)") from None
