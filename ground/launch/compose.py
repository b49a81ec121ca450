"""``goalswap compose SCENARIO > docker-compose.yml``: a docker-compose file for a field swarm.

Services (one image for all, ``docker/Dockerfile``; the entrypoint is ``goalswap``):

* ``router`` — zenohd from the zenoh project's image (``eclipse/zenoh``, the pinned 1.10
  version) configured by docker/zenohd.json5 (docker/zenohd-secure.json5 with ``--secure``),
  or ``goalswap router`` (``--router goalswap``), listening on tcp/0.0.0.0:7447 inside its
  container, published on the host's 127.0.0.1:7447 only (``--publish-addr 0.0.0.0`` or a
  LAN address lets ground tools and the routers of other hosts connect);
* ``plant`` — the world process hosting every vehicle, or ``plant-<i>`` (one per vehicle,
  ``--plant per-vehicle``), or none (``--plant none``: real PX4 / SITL elsewhere);
* ``leader``, ``agent-<i>`` for each follower, ``recorder`` and ``monitor``.

No top-level ``name:`` (docker-compose 1.29 rejects it): the header says ``-p
goalswap-<swarm>``, so one file runs under Compose v2 and 1.29. ``--network host`` puts every
service in the host's network namespace on 127.0.0.1 (one machine, tests; ``--publish-port``
is then the router's port and ``--port-offset`` shifts the MAVLink ports).

Topology (why it looks like this):

* zenoh: every session connects to ``tcp/router:7447`` explicitly; multicast scouting is off
  in every goalswap process and would not cross docker networks anyway.
* MAVLink: each agent reaches its vehicle over the compose network with
  ``--mavlink udpout:<plant>:<14580+i-1>`` — the port PX4 SITL instance i-1 (and the plant)
  listens on for its offboard link. The plant binds 0.0.0.0 and, like PX4, learns its peer
  from the first valid packet (the agent's 1 Hz heartbeat), so no container needs to know
  another's address in advance, every container keeps its own network namespace (a
  restarted plant does not take the agents' network with it, as ``network_mode:
  service:plant`` would), and the same flags work across hosts or against a flight
  controller's companion port.

Security (``--secure DIR``, a profile made with ``goalswap secure init DIR --router-host
router``): every endpoint is ``tls/router:7447`` and every service runs ``--secure /secure``
with only its own part of the profile mounted read-only (``profile.json``, ``ca.pem``, its
role's directory; the router its user dictionary and access rules; agent i vehicle i's
MAVLink key; the plant every vehicle key) — never baked into the image, never another
role's secrets. The files must be readable by the image's user (uid 1000) and by no one
else: ``chown -R 1000 DIR`` (modes stay 0600/0700).

Healthchecks run ``goalswap health ROLE`` (zenoh-level liveness, bounded in time);
``depends_on`` waits for the router (everyone) and the plant (agents) to be healthy. The
leader itself waits until every follower's vehicle is in OFFBOARD before it starts the
mission clock, so no further ordering is needed.

The YAML is written by a small deterministic emitter (block mappings, every scalar and
flow list in JSON syntax, which YAML reads as is), so the same arguments give the same bytes.
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import sys
from collections.abc import Mapping, Sequence
from pathlib import PurePosixPath
from typing import Any

from ground.launch.agent_command import agent_command
from ground.secure.acl import build_acl
from gscommon.errors import GoalswapError
from gscommon.keys import Keys
from gscommon.scenario import load_scenario
from gscommon.validate import OneLineParser, port_number
from sim_plant.ports import PortConfig, check_port_layout, max_vehicles, parse_vehicle_ids

__all__ = ["ComposeError", "ComposeOptions", "build_compose", "build_parser", "dump_yaml",
           "main", "render"]

ROUTER_SERVICE = "router"
ZENOH_PORT = 7447
# the eclipse-zenoh version pyproject.toml pins (1.10.x); zenohd speaks the same protocol
ZENOHD_IMAGE = "eclipse/zenoh:1.10.2"
ZENOHD_CONFIG = "zenohd.json5"
ZENOHD_SECURE_CONFIG = "zenohd-secure.json5"
ZENOHD_CONFIG_MOUNT = "/etc/zenoh"
# zenohd's REST plugin, bound to the router's loopback only: its healthcheck asks it
ZENOHD_REST = "127.0.0.1:8000"
SCENARIO_MOUNT = "/scenarios"
SECURE_MOUNT = "/secure"
RUNS_MOUNT = "/runs"


class ComposeError(GoalswapError):
    """A compose option that cannot produce a working file."""


def _swarm_name(text: str) -> str:
    try:
        Keys(text)
    except ValueError as exc:
        raise ComposeError(f"--swarm: {exc}") from None
    if not re.fullmatch(r"[a-z0-9][a-z0-9_-]*", text):
        raise ComposeError(f"--swarm {text!r}: a compose project and service names need "
                           "lowercase letters, digits, '-' and '_'")
    return text


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(
        prog="goalswap compose",
        description="Print a docker-compose file (YAML) for a field swarm of SCENARIO: zenoh "
                    "router, plant, leader, one service per follower, recorder, monitor.")
    ap.add_argument("scenario", help="scenario TOML file (must lie in --scenarios-dir)")
    ap.add_argument("--swarm", default=None,
                    help="swarm name, key prefix gs/<swarm> (default: the scenario's name)")
    ap.add_argument("--image", default="goalswap:latest",
                    help="image of every service (default goalswap:latest, built from "
                         "docker/Dockerfile)")
    ap.add_argument("--runs-dir", default="../runs",
                    help="host directory mounted at /runs, relative to the compose file "
                         "(default ../runs); the recording goes to /runs/<swarm>/")
    ap.add_argument("--scenarios-dir", default=None,
                    help="host directory holding the scenario, relative to the compose file, "
                         "mounted read-only at /scenarios (default: ../<the scenario's "
                         "directory as given>, right for a file written into docker/)")
    ap.add_argument("--plant", choices=("shared", "per-vehicle", "none"), default="shared",
                    help="one world process for all vehicles (shared, default), one plant "
                         "service per vehicle, or none (PX4 SITL / hardware: see --mavlink-host)")
    ap.add_argument("--mavlink-host", default=None, metavar="HOST",
                    help="with --plant none: host (or host:BASE_PORT) where vehicle i listens "
                         "on BASE_PORT+i-1 (default base 14580, PX4 SITL's offboard port)")
    ap.add_argument("--followers", default=None, metavar="I,J-K",
                    help="only these follower ids get a service (default: all; for a swarm "
                         "split across hosts)")
    ap.add_argument("--no-leader", action="store_true",
                    help="no leader service (it runs on another host)")
    ap.add_argument("--no-record", action="store_true", help="no recorder service")
    ap.add_argument("--no-monitor", action="store_true", help="no monitor service")
    ap.add_argument("--no-ga", action="store_true", help="agents never exchange goals")
    ap.add_argument("--router-connect", action="append", default=[], metavar="ENDPOINT",
                    help="the router also connects to this router (another host's, e.g. "
                         "tcp/10.0.0.2:7447); repeatable")
    ap.add_argument("--publish-mavlink", action="store_true",
                    help="publish the plant's offboard UDP ports on the host (agents on other "
                         "hosts then use --plant none --mavlink-host THIS_HOST)")
    ap.add_argument("--publish-port", type=port_number(lo=0), default=ZENOH_PORT, metavar="PORT",
                    help=f"host port published for the router's {ZENOH_PORT} (default "
                         f"{ZENOH_PORT}; 0: not published)")
    ap.add_argument("--publish-addr", default="127.0.0.1", metavar="ADDR",
                    help="host address the router's port is published on (default 127.0.0.1: "
                         "this host only; 0.0.0.0 every interface)")
    ap.add_argument("--network", choices=("bridge", "host"), default="bridge",
                    help="bridge (default): one compose network, services by name; host: "
                         "every service in the host's network namespace on 127.0.0.1 "
                         "(one machine, tests); --publish-port is then the router's port")
    ap.add_argument("--port-offset", type=port_number(lo=0), default=0, metavar="K",
                    help="added to every MAVLink port of the plant and the agents (the "
                         "plant's --port-offset; default 0: PX4 SITL's ports)")
    ap.add_argument("--router", choices=("zenohd", "goalswap"), default="zenohd",
                    help="zenohd (default): the zenoh project's router image configured "
                         "from docker/zenohd.json5; goalswap: `goalswap router` in the "
                         "goalswap image (machines that cannot pull --router-image)")
    ap.add_argument("--router-image", default=ZENOHD_IMAGE, metavar="IMAGE",
                    help=f"image of the zenohd router (default {ZENOHD_IMAGE}, the version "
                         "of the eclipse-zenoh package goalswap pins)")
    ap.add_argument("--docker-dir", default=".", metavar="DIR",
                    help="host directory holding zenohd*.json5, relative to the compose file "
                         "(default .: the file is written into docker/)")
    ap.add_argument("--secure", default=None, metavar="DIR",
                    help="security profile directory (goalswap secure init DIR --router-host "
                         "router), relative to the compose file like --runs-dir: TLS, "
                         "per-role credentials, MAVLink signing; each service mounts its part")
    return ap


class ComposeOptions:
    """Validated options (everything the file depends on)."""

    def __init__(self, args: argparse.Namespace, argv: Sequence[str]) -> None:
        self.scenario_arg = args.scenario
        self.sc = load_scenario(args.scenario)
        self.swarm = _swarm_name(args.swarm if args.swarm is not None else self.sc.name)
        if not args.image or any(c.isspace() for c in args.image):
            raise ComposeError(f"--image {args.image!r}: expected an image reference")
        self.image = args.image
        self.runs_dir = _host_dir(args.runs_dir, "--runs-dir")
        scen = PurePosixPath(args.scenario.replace("\\", "/"))
        default_dir = str(PurePosixPath("..") / scen.parent) if not scen.is_absolute() \
            else str(scen.parent)
        self.scenarios_dir = _host_dir(args.scenarios_dir or default_dir, "--scenarios-dir")
        self.scenario_in_container = f"{SCENARIO_MOUNT}/{scen.name}"
        self.plant = args.plant
        if self.plant == "shared":
            _check_shared_plant(self.sc.n_agents, self.sc.name)
        n = self.sc.n_agents
        self.followers = (_followers(args.followers, n, self.sc.name) if args.followers
                          else tuple(range(1, n + 1)))
        self.mavlink_host, self.mavlink_base = _mavlink_host(args.plant, args.mavlink_host, n)
        for ep in args.router_connect:
            if not re.fullmatch(r"(tcp|udp|tls|quic)/[^\s/\"']+:\d+", ep):
                raise ComposeError(f"--router-connect {ep!r}: expected e.g. tcp/10.0.0.2:7447")
        self.router_connect = tuple(args.router_connect)
        self.publish_port = args.publish_port
        import ipaddress

        try:
            self.publish_addr = str(ipaddress.ip_address(args.publish_addr))
        except ValueError:
            raise ComposeError(f"--publish-addr {args.publish_addr!r}: expected an IP address "
                               "(127.0.0.1, 0.0.0.0, a LAN address)") from None
        self.secure = _host_dir(args.secure, "--secure") if args.secure else None
        if self.secure and any(not ep.startswith("tls/") for ep in self.router_connect):
            raise ComposeError("--router-connect with --secure: expected tls/HOST:PORT")
        if args.publish_mavlink and args.plant == "none":
            raise ComposeError("--publish-mavlink needs a plant service (not --plant none)")
        self.publish_mavlink = args.publish_mavlink
        self.leader = not args.no_leader
        self.record = not args.no_record
        self.monitor = not args.no_monitor
        self.no_ga = args.no_ga
        self.argv = tuple(argv)
        self._network_and_router(args, n)

    def _network_and_router(self, args: argparse.Namespace, n: int) -> None:
        self.network = args.network
        if self.network == "host" and args.publish_mavlink:
            raise ComposeError("--publish-mavlink with --network host: the plant's ports are "
                               "the host's already")
        if self.network == "host" and not args.publish_port:
            raise ComposeError("--publish-port 0 with --network host: the router needs a "
                               "port (it is the host's)")
        self.port_offset = args.port_offset
        if args.plant != "none":
            self.mavlink_base += self.port_offset
        if not 0 < self.mavlink_base < 65536 - n:
            raise ComposeError(f"--port-offset {self.port_offset}: MAVLink ports beyond 65535")
        self.router = args.router
        if not args.router_image or any(c.isspace() for c in args.router_image):
            raise ComposeError(f"--router-image {args.router_image!r}: expected an image "
                               "reference")
        self.router_image = args.router_image
        self.docker_dir = _host_dir(args.docker_dir, "--docker-dir")
        if self.router == "zenohd" and self.secure and self.network == "host":
            raise ComposeError("--secure --network host with --router zenohd: its health "
                               "probe (REST on 127.0.0.1:8000) would be the host's; use "
                               "--router goalswap")
        if self.router == "zenohd" and self.secure and self.router_connect:
            raise ComposeError("--secure --router-connect with --router zenohd: zenohd "
                               "would need the router's password in its file; use "
                               "--router goalswap")

    @property
    def proto(self) -> str:
        return "tls" if self.secure else "tcp"

    @property
    def router_host(self) -> str:
        return "127.0.0.1" if self.network == "host" else ROUTER_SERVICE

    @property
    def router_port(self) -> int:
        """The port the router listens on inside its network namespace."""
        return self.publish_port if self.network == "host" else ZENOH_PORT

    @property
    def zenoh(self) -> str:
        return f"{self.proto}/{self.router_host}:{self.router_port}"

    @property
    def router_listen(self) -> str:
        host = "127.0.0.1" if self.network == "host" else "0.0.0.0"
        return f"{self.proto}/{host}:{self.router_port}"

    def secure_args(self) -> list[str]:
        return ["--secure", SECURE_MOUNT] if self.secure else []

    def secure_volumes(self, role: str, vehicles: Sequence[int] = ()) -> list[str]:
        """``role``'s part of the profile, read-only (see the module docstring)."""
        if not self.secure:
            return []
        d, m = self.secure, SECURE_MOUNT
        vols = [f"{d}/profile.json:{m}/profile.json:ro", f"{d}/ca.pem:{m}/ca.pem:ro",
                f"{d}/roles/{role}:{m}/roles/{role}:ro"]
        if role == "router":
            vols.append(f"{d}/router:{m}/router:ro")
        vols += [f"{d}/mavlink/vehicle-{v}.key:{m}/mavlink/vehicle-{v}.key:ro"
                 for v in vehicles]
        return vols


def _check_shared_plant(n: int, scenario_name: str) -> None:
    """One plant service hosts every vehicle on PX4 SITL's ports (GCS links on): refuse what
    ``sim_plant.ports.check_port_layout`` would refuse at its start, in a restart loop."""
    try:
        check_port_layout(PortConfig(), tuple(range(1, n + 1)), gcs=True)
    except GoalswapError:
        raise ComposeError(f"scenario {scenario_name!r} has {n} followers, but one shared "
                           f"plant hosts at most {max_vehicles(PortConfig(), gcs=True)} on "
                           "PX4 SITL's ports; use --plant per-vehicle") from None


def _followers(text: str, n: int, scenario_name: str) -> tuple[int, ...]:
    """``--followers I,J-K``: the sorted follower ids, each in 1..n."""
    try:
        ids = parse_vehicle_ids(text)
    except GoalswapError:  # the plant's PlantConfigError
        raise ComposeError(f"--followers: expected ids like 1,2,5-7, found {text!r}") from None
    bad = [i for i in ids if not 1 <= i <= n]
    if bad:
        raise ComposeError(f"--followers: id {bad[0]} is not in 1..{n} (scenario "
                           f"{scenario_name!r} has {n} followers)")
    return tuple(sorted(set(ids)))


def _mavlink_host(plant: str, text: str | None, n: int) -> tuple[str, int]:
    """(host, base port) of the vehicles' offboard links: ("", PX4 SITL's base) with a plant
    service (the host is then the plant's service), ``--mavlink-host`` with ``--plant none``."""
    base = PortConfig().offboard_local
    if plant != "none":
        if text:
            raise ComposeError("--mavlink-host is only for --plant none")
        return "", base
    if not text:
        raise ComposeError("--plant none needs --mavlink-host HOST[:BASE_PORT] (where "
                           "the vehicles' offboard links listen)")
    host, sep, port = text.rpartition(":")
    if sep and port.isdigit():
        base = int(port)
    else:
        host = text
    if not host or not 0 < base < 65536 - n:
        raise ComposeError(f"--mavlink-host {text!r}: expected HOST or HOST:BASE_PORT")
    return host, base


def _host_dir(text: str, flag: str) -> str:
    if not text or any(c in text for c in ":\n\"'") or text != text.strip():
        raise ComposeError(f"{flag} {text!r}: expected a directory path without ':' or quotes")
    return text


def plant_service(opts: ComposeOptions, vehicle: int) -> str:
    """The service hosting ``vehicle`` (or the MAVLink host with ``--plant none``)."""
    if opts.network == "host" and opts.plant != "none":
        return "127.0.0.1"
    if opts.plant == "shared":
        return "plant"
    if opts.plant == "per-vehicle":
        return f"plant-{vehicle}"
    return opts.mavlink_host


def _health(role: str, opts: ComposeOptions, *extra: str, zenoh: str | None = None,
            interval_s: int = 10) -> dict[str, Any]:
    # --timeout stays below the check's own timeout so a wedged check reports its reason
    return {
        "test": ["CMD", "goalswap", "health", role, *extra, "--swarm", opts.swarm,
                 "--zenoh", zenoh or opts.zenoh, "--timeout", "5", *opts.secure_args()],
        "interval": f"{interval_s}s", "timeout": "8s", "retries": 3, "start_period": "30s",
    }


def _base(opts: ComposeOptions, restart: str) -> dict[str, Any]:
    base: dict[str, Any] = {"image": opts.image, "init": True, "restart": restart}
    if opts.network == "host":
        base["network_mode"] = "host"
    return base


def _needs(*services: str) -> dict[str, Any]:
    return {s: {"condition": "service_healthy"} for s in services}


def build_compose(opts: ComposeOptions) -> dict[str, Any]:
    """The compose document as plain dicts/lists/str/int/bool (see :func:`dump_yaml`)."""
    scen_vol = f"{opts.scenarios_dir}:{SCENARIO_MOUNT}:ro"
    services: dict[str, Any] = {ROUTER_SERVICE: _router_service(opts)}
    services |= _plant_services(opts, scen_vol)
    if opts.leader:
        # on-failure: a leader that exits 0 ended its mission on purpose
        services["leader"] = _base(opts, "on-failure:5") | {
            "command": ["leader", opts.scenario_in_container, "--swarm", opts.swarm,
                        "--zenoh", opts.zenoh, *opts.secure_args()],
            "volumes": [scen_vol, *opts.secure_volumes("leader"),
                        *opts.secure_volumes("monitor")],  # monitor: its healthcheck's role
            "depends_on": _needs(ROUTER_SERVICE),
            "healthcheck": _health("leader", opts)}
    for i in opts.followers:
        services[f"agent-{i}"] = _agent_service(opts, i, scen_vol)
    services |= _ground_services(opts, scen_vol)
    for svc in services.values():  # a role's part and its healthcheck's share profile files
        if "volumes" in svc:  # (compose rejects a repeated mount)
            svc["volumes"] = list(dict.fromkeys(svc["volumes"]))
    # no top-level `name:` (docker-compose 1.29 rejects it): the project name goes on the
    # command line (`-p goalswap-<swarm>`, see the header) or in COMPOSE_PROJECT_NAME
    return {"services": services}


def project_name(opts: ComposeOptions) -> str:
    """The compose project name the header tells users to pass with ``-p``."""
    return f"goalswap-{opts.swarm}"


def _router_service(opts: ComposeOptions) -> dict[str, Any]:
    if opts.router == "zenohd":
        router = _zenohd_service(opts)
    else:
        router_cmd = ["router", "--listen", opts.router_listen, *opts.secure_args()]
        for ep in opts.router_connect:
            router_cmd += ["--connect", ep]
        router = _base(opts, "unless-stopped") | {"command": router_cmd}
        if opts.secure:
            router["volumes"] = [*opts.secure_volumes("router"),
                                 *opts.secure_volumes("monitor")]
    if opts.publish_port and opts.network == "bridge":
        router["ports"] = [f"{opts.publish_addr}:{opts.publish_port}:{ZENOH_PORT}"]
    if opts.router == "goalswap":
        router["healthcheck"] = _health(
            "router", opts, zenoh=f"{opts.proto}/127.0.0.1:{opts.router_port}")
    return router


def _zenohd_service(opts: ComposeOptions) -> dict[str, Any]:
    """zenohd (the eclipse/zenoh image: alpine, entrypoint ``/zenohd``) configured from
    docker/zenohd.json5 or, with ``--secure``, docker/zenohd-secure.json5 (the same keys plus
    TLS, user/password and the profile's access rules, read from /secure)."""
    conf = ZENOHD_SECURE_CONFIG if opts.secure else ZENOHD_CONFIG
    cmd = ["--config", f"{ZENOHD_CONFIG_MOUNT}/{conf}", "--listen", opts.router_listen]
    for ep in opts.router_connect:
        cmd += ["--connect", ep]
    if opts.secure:
        # the profile's rules for this swarm (what `goalswap secure init` writes into
        # router/acl.json5); zenoh reads one configuration file, so they come as --cfg
        acl = build_acl(opts.swarm, range(1, opts.sc.n_agents + 1))
        cmd += ["--cfg", "access_control:" + json.dumps(acl, separators=(",", ":"))]
    # the image's /entrypoint.sh passes "$@" unquoted through a shell: call zenohd itself
    router: dict[str, Any] = {"image": opts.router_image, "init": True,
                              "restart": "unless-stopped", "entrypoint": ["/zenohd"]}
    if opts.network == "host":
        router["network_mode"] = "host"
    router["command"] = cmd
    vols = [f"{opts.docker_dir}/{conf}:{ZENOHD_CONFIG_MOUNT}/{conf}:ro"]
    if opts.secure:
        # zenohd reads its files as root: the router's part of the profile, no more
        d, m = opts.secure, SECURE_MOUNT
        vols += [f"{d}/ca.pem:{m}/ca.pem:ro", f"{d}/roles/router:{m}/roles/router:ro",
                 f"{d}/router:{m}/router:ro"]
    router["volumes"] = vols
    # busybox wget asks the REST plugin (bound to the router's loopback) for the router's
    # own admin entry: answered once zenohd runs with its configuration
    router["healthcheck"] = {
        "test": ["CMD", "wget", "-q", "-T", "5", "-O", "/dev/null",
                 f"http://{ZENOHD_REST}/@/*/router"],
        "interval": "10s", "timeout": "8s", "retries": 3, "start_period": "10s"}
    return router


def _plant_services(opts: ComposeOptions, scen_vol: str) -> dict[str, Any]:
    """``plant`` (shared), ``plant-<i>`` (per-vehicle) or nothing (``--plant none``)."""
    bind = "127.0.0.1" if opts.network == "host" else "0.0.0.0"
    plant_cmd = ["plant", opts.scenario_in_container, "--host", bind, "--truth",
                 opts.swarm, "--zenoh-connect", opts.zenoh, *opts.secure_args()]
    if opts.port_offset:
        plant_cmd += ["--port-offset", str(opts.port_offset)]
    base_port = opts.mavlink_base
    services: dict[str, Any] = {}
    if opts.plant == "shared":
        plant = _base(opts, "on-failure:5") | {"command": plant_cmd, "volumes": [
            scen_vol, *opts.secure_volumes("plant", range(1, opts.sc.n_agents + 1)),
            *opts.secure_volumes("monitor")]}
        if opts.publish_mavlink:
            lo, hi = base_port, base_port + opts.sc.n_agents - 1
            plant["ports"] = [f"{lo}-{hi}:{lo}-{hi}/udp"]
        services["plant"] = plant | {"depends_on": _needs(ROUTER_SERVICE),
                                     "healthcheck": _health("plant", opts)}
    elif opts.plant == "per-vehicle":
        for i in opts.followers:
            plant = _base(opts, "on-failure:5") | {
                "command": plant_cmd + ["--vehicles", str(i)], "volumes": [
                    scen_vol, *opts.secure_volumes("plant", [i]),
                    *opts.secure_volumes("monitor")]}
            if opts.publish_mavlink:
                plant["ports"] = [f"{base_port + i - 1}:{base_port + i - 1}/udp"]
            services[f"plant-{i}"] = plant | {
                "depends_on": _needs(ROUTER_SERVICE),
                "healthcheck": _health("plant", opts, "--id", str(i))}
    return services


def _plant_name(opts: ComposeOptions, vehicle: int) -> str:
    return "plant" if opts.plant == "shared" else f"plant-{vehicle}"


def _agent_service(opts: ComposeOptions, i: int, scen_vol: str) -> dict[str, Any]:
    """Follower ``i``, reaching its vehicle at ``udpout:<plant service or host>:<port>``."""
    host = plant_service(opts, i)
    cmd = agent_command(opts.scenario_in_container, i, opts.swarm, opts.zenoh,
                        f"udpout:{host}:{opts.mavlink_base + i - 1}", no_ga=opts.no_ga,
                        secure=SECURE_MOUNT if opts.secure else None)
    needs = [ROUTER_SERVICE] + ([_plant_name(opts, i)] if opts.plant != "none" else [])
    agent = _base(opts, "on-failure:5") | {"command": cmd, "volumes": [
        scen_vol, *opts.secure_volumes(f"follower-{i}", [i]), *opts.secure_volumes("monitor")]}
    if opts.plant == "none" and opts.network == "bridge":  # e.g. PX4 SITL on the host
        agent["extra_hosts"] = ["host.docker.internal:host-gateway"]
    return agent | {"depends_on": _needs(*needs),
                    # 30 s: on a small machine 14 checks every 10 s cost more CPU than they tell
                    "healthcheck": _health("follower", opts, "--id", str(i), interval_s=30)}


def _ground_services(opts: ComposeOptions, scen_vol: str) -> dict[str, Any]:
    """``recorder`` and ``monitor``, unless switched off."""
    sc_path, zen = opts.scenario_in_container, opts.zenoh
    services: dict[str, Any] = {}
    if opts.record:
        # restart "no": a restarted recorder would overwrite the recording it crashed in
        services["recorder"] = _base(opts, "no") | {
            "command": ["record", "--out", f"{RUNS_MOUNT}/{opts.swarm}/recording.mcap",
                        "--swarm", opts.swarm, "--zenoh", zen, "--scenario", sc_path,
                        *opts.secure_args()],
            "volumes": [scen_vol, f"{opts.runs_dir}:{RUNS_MOUNT}",
                        *opts.secure_volumes("recorder")],
            "depends_on": _needs(ROUTER_SERVICE)}
    if opts.monitor:
        # plain text for `docker compose logs`; every 5 s so the log stays readable
        services["monitor"] = _base(opts, "unless-stopped") | {
            "command": ["monitor", "--swarm", opts.swarm, "--zenoh", zen, "--scenario", sc_path,
                        "--plain", "--interval", "5", *opts.secure_args()],
            "volumes": [scen_vol, *opts.secure_volumes("monitor")],
            "depends_on": _needs(ROUTER_SERVICE)}
    return services


# ---------------------------------------------------------------------- YAML emitter
_PLAIN_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]*")


def _scalar(value: Any) -> str:
    if isinstance(value, bool | int | str):
        return json.dumps(value, ensure_ascii=True)
    if isinstance(value, list) and all(isinstance(v, bool | int | str) for v in value):
        return json.dumps(value, ensure_ascii=True)
    raise TypeError(f"dump_yaml: cannot write {type(value).__name__} {value!r} as a scalar")


def dump_yaml(doc: Mapping[str, Any], indent: int = 0) -> str:
    """Block mappings, two spaces per level; scalars and lists of scalars in JSON syntax
    (valid YAML 1.2 flow scalars); empty mappings as ``{}``. Deterministic: key order is
    insertion order."""
    out: list[str] = []
    pad = " " * indent
    for key, value in doc.items():
        k = key if _PLAIN_KEY.fullmatch(key) else json.dumps(key)
        if isinstance(value, Mapping):
            if value:
                out.append(f"{pad}{k}:\n{dump_yaml(value, indent + 2)}")
            else:
                out.append(f"{pad}{k}: {{}}\n")
        else:
            out.append(f"{pad}{k}: {_scalar(value)}\n")
    return "".join(out)


def render(opts: ComposeOptions) -> str:
    """The whole file: a header naming the command that made it, then the document."""
    cmd = " ".join(shlex.quote(a) for a in ("goalswap", "compose", *opts.argv))
    n_f = len(opts.followers)
    router = f"zenohd ({opts.router_image})" if opts.router == "zenohd" else "goalswap router"
    head = [
        f"# Generated by `{cmd}` - do not edit; regenerate.",
        f"# Swarm {opts.swarm!r}: scenario {opts.sc.name!r}, {n_f} follower service(s), "
        f"plant {opts.plant}.",
        "# Build the image first (from the repository root):",
        "#   docker build -f docker/Dockerfile -t goalswap:latest .",
        f"# then (Compose v2; docker-compose 1.29 takes the same -p/-f): docker compose -p "
        f"{project_name(opts)} -f <this file> up -d",
        f"#   docker compose -p {project_name(opts)} -f <this file> logs -f monitor",
        f"# router: {router}; network: {opts.network}.",
        f"# zenoh: every process connects to {opts.zenoh} (no multicast scouting)"
        + (f"; profile {opts.secure} mounted per role at {SECURE_MOUNT}." if opts.secure else
           "; INSECURE (no --secure): anyone who reaches the router commands the swarm."),
        f"# MAVLink: agent i sends to udpout:<plant>:<{opts.mavlink_base}+i-1>; the plant binds "
        "its address and",
        "# learns each agent's address from its heartbeat, as PX4 does (docs/deployment.md).",
    ]
    return "\n".join(head) + "\n" + dump_yaml(build_compose(opts))


def main(argv: list[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(args_list)
    sys.stdout.write(render(ComposeOptions(args, args_list)))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
