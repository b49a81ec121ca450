"""``goalswap compose`` and docker/: structural checks (no docker engine runs here).

The compose file is read back with a small loader for exactly the YAML subset our emitter
writes (and with PyYAML too, when it is importable); every service's command is parsed by
the argparse parser of the goalswap subcommand it runs; endpoints, MAVLink ports, follower
services, healthchecks and depends_on are checked against each other and the scenario; the
committed docker/docker-compose.yml must equal a fresh ``goalswap compose
scenarios/sphere14.toml``. The MAVLink topology itself (agent ``udpout:`` to a plant bound
on 0.0.0.0 that learns its peer) is exercised on loopback with the plant flags of the file.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from ground.cli import COMMANDS
from ground.cli import main as cli_main
from ground.launch import compose
from ground.launch.processes import free_udp_offset
from tests.conftest import ROOT, SCENARIOS

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

COMMITTED = ROOT / "docker" / "docker-compose.yml"
DOCKER_DIR = ROOT / "docker"
ROUTER_EP = "tcp/router:7447"

# flags of commands whose modules may not be importable yet (built by another engineer)
DOCUMENTED_FLAGS = {
    "record": {"--out", "--swarm", "--zenoh", "--scenario"},
    "monitor": {"--swarm", "--zenoh", "--mode", "--scenario", "--once", "--json", "--plain",
                "--interval"},
}


# ---------------------------------------------------------------------- YAML subset loader
def load_subset(text: str) -> dict[str, Any]:
    """Block mappings (2-space indent) whose leaves are JSON values: what dump_yaml writes.
    Raises ValueError on anything else, so a change of the emitter shows up here."""
    root: dict[str, Any] = {}
    stack: list[tuple[int, dict[str, Any]]] = [(-1, root)]
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        m = re.fullmatch(r"( *)([A-Za-z_][A-Za-z0-9_.-]*|\"[^\"]*\"):( (.*))?", line)
        if not m:
            raise ValueError(f"line {n}: not in the subset: {line!r}")
        indent, key, value = len(m.group(1)), m.group(2), m.group(4)
        key = json.loads(key) if key.startswith('"') else key
        while stack[-1][0] >= indent:
            stack.pop()
        parent = stack[-1][1]
        if indent % 2 or key in parent:
            raise ValueError(f"line {n}: bad indent or duplicate key {key!r}")
        if value is None:
            child: dict[str, Any] = {}
            parent[key] = child
            stack.append((indent, child))
        else:
            parent[key] = json.loads(value)
    return root


@pytest.fixture(autouse=True)
def _in_repo_root(monkeypatch: pytest.MonkeyPatch) -> None:
    # scenario paths are given as a user in the repository root would (the committed file's
    # header names `scenarios/sphere14.toml`)
    monkeypatch.chdir(ROOT)


@pytest.fixture(scope="module")
def committed() -> dict[str, Any]:
    return load_subset(COMMITTED.read_text())


def generate(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    assert cli_main(["compose", *args]) == 0
    return capsys.readouterr().out


# ---------------------------------------------------------------------- parsing commands
class _Parsed(BaseException):  # BaseException: no `except Exception` in a main() eats it
    def __init__(self, ns: argparse.Namespace) -> None:
        self.ns = ns


def parse_command(cmd: list[str], monkeypatch: pytest.MonkeyPatch) -> argparse.Namespace:
    """Run the goalswap subcommand's real ``main`` until its argparse parser returns."""
    assert cmd and cmd[0] in COMMANDS, f"unknown goalswap command in {cmd}"
    name, rest = cmd[0], cmd[1:]
    try:
        module = importlib.import_module(COMMANDS[name][0])
    except ImportError:
        flags = {a.split("=", 1)[0] for a in rest if a.startswith("--")}
        assert flags <= DOCUMENTED_FLAGS[name], f"{name}: unknown flags {flags}"
        return argparse.Namespace(**{f.lstrip("-").replace("-", "_"): v for f, v in
                                     zip(rest[::2], rest[1::2], strict=False)})
    original = argparse.ArgumentParser.parse_args

    def capture(self: argparse.ArgumentParser, args: Any = None, namespace: Any = None) -> Any:
        raise _Parsed(original(self, args, namespace))

    with monkeypatch.context() as m:
        m.setattr(argparse.ArgumentParser, "parse_args", capture)
        try:
            module.main(rest)
        except _Parsed as p:
            return p.ns
        except SystemExit as exc:  # argparse rejected it
            raise AssertionError(f"goalswap {' '.join(cmd)}: argparse exit {exc.code}") \
                from None
    raise AssertionError(f"goalswap {name}: main() returned without parsing arguments")


def zenohd_command(svc: dict[str, Any]) -> argparse.Namespace:
    """The router service's zenohd command line, parsed with zenohd's own flags (`zenohd
    --help` of 1.10: -c/--config, -l/--listen, -e/--connect, --cfg KEY:VALUE)."""
    assert svc["image"] == compose.ZENOHD_IMAGE and svc["entrypoint"] == ["/zenohd"]
    ap = argparse.ArgumentParser(prog="zenohd", exit_on_error=False)
    ap.add_argument("-c", "--config")
    ap.add_argument("-l", "--listen", action="append", default=[])
    ap.add_argument("-e", "--connect", action="append", default=[])
    ap.add_argument("--cfg", action="append", default=[])
    return ap.parse_args(svc["command"])


def zenohd_config(svc: dict[str, Any], docker_dir: Path = DOCKER_DIR) -> Any:
    """The zenoh.Config the router service runs with: its mounted file (read with zenoh's
    own parser) plus its --listen/--connect/--cfg, applied as zenohd applies them."""
    import zenoh

    ns = zenohd_command(svc)
    mounts = {v.split(":")[1]: v.split(":")[0] for v in svc["volumes"]}
    host = docker_dir / mounts[ns.config]
    conf = zenoh.Config.from_file(str(host))
    if ns.listen:
        conf.insert_json5("listen/endpoints", json.dumps(ns.listen))
    if ns.connect:
        conf.insert_json5("connect/endpoints", json.dumps(ns.connect))
    for kv in ns.cfg:
        key, _, value = kv.partition(":")
        conf.insert_json5(key, value)
    return conf


def test_every_service_command_and_healthcheck_parses(committed, monkeypatch):
    for name, svc in committed["services"].items():
        if name == "router":
            conf = zenohd_config(svc)
            assert json.loads(conf.get_json("mode")) == "router"
            rest = json.loads(conf.get_json("plugins"))["rest"]["http_port"]
            probe = svc["healthcheck"]["test"]
            assert probe[:2] == ["CMD", "wget"] and probe[-1] == f"http://{rest}/@/*/router"
            assert rest.startswith("127.0.0.1:")  # the container's loopback only
            continue
        ns = parse_command(svc["command"], monkeypatch)
        assert ns is not None, name
        hc = svc.get("healthcheck")
        if hc is not None:
            assert hc["test"][:3] == ["CMD", "goalswap", "health"], name
            parse_command(hc["test"][2:], monkeypatch)


# ---------------------------------------------------------------------- structure
def test_committed_file_equals_a_fresh_generation(capsys):
    fresh = generate(capsys, "scenarios/sphere14.toml")
    assert fresh == COMMITTED.read_text(), \
        "regenerate: goalswap compose scenarios/sphere14.toml > docker/docker-compose.yml"
    assert generate(capsys, "scenarios/sphere14.toml") == fresh  # deterministic


def test_emitter_round_trips_and_pyyaml_agrees_when_available(committed, capsys):
    args = compose.build_parser().parse_args(["scenarios/sphere14.toml"])
    doc = compose.build_compose(compose.ComposeOptions(args, ["scenarios/sphere14.toml"]))
    assert committed == doc
    try:
        import yaml  # type: ignore[import-untyped]
    except ImportError:
        return
    assert yaml.safe_load(COMMITTED.read_text()) == doc


def test_services_cover_the_scenario(committed, sphere14):
    services = committed["services"]
    agents = {int(n.split("-")[1]) for n in services if n.startswith("agent-")}
    assert agents == set(range(1, sphere14.n_agents + 1)) and len(agents) == 14
    assert {"router", "plant", "leader", "recorder", "monitor"} <= set(services)
    # docker-compose 1.29 rejects a top-level name: the header gives `-p goalswap-sphere14`
    assert "name" not in committed
    assert "-p goalswap-sphere14 -f" in COMMITTED.read_text().split("services:")[0]
    for name, svc in services.items():
        want = compose.ZENOHD_IMAGE if name == "router" else "goalswap:latest"
        assert svc["image"] == want, name
        assert svc["restart"] in ("no", "unless-stopped", "always") or \
            re.fullmatch(r"on-failure(:\d+)?", svc["restart"]), name


def test_zenoh_endpoints_all_point_at_the_router(committed, monkeypatch):
    services = committed["services"]
    router = zenohd_command(services["router"])
    assert router.listen == ["tcp/0.0.0.0:7447"]
    assert services["router"]["ports"] == ["127.0.0.1:7447:7447"]  # this host only
    host, port = ROUTER_EP.split("/")[1].split(":")
    assert host in services and router.listen[0].endswith(f":{port}")
    for name, svc in services.items():
        cmd = svc["command"]
        for flag in ("--zenoh", "--zenoh-connect"):
            for i, a in enumerate(cmd):
                if a == flag:
                    assert cmd[i + 1] == ROUTER_EP, (name, cmd)
        if name != "router":
            assert "--zenoh" in cmd or "--zenoh-connect" in cmd, name
            assert svc["depends_on"]["router"] == {"condition": "service_healthy"}, name
        hc = svc.get("healthcheck")
        if hc and name != "router":
            ep = hc["test"][hc["test"].index("--zenoh") + 1]
            assert ep == ROUTER_EP, name
            assert hc["test"][hc["test"].index("--swarm") + 1] == "sphere14"


def test_mavlink_ports_of_plant_and_agents_pair_up(committed, monkeypatch, sphere14):
    services = committed["services"]
    plant = parse_command(services["plant"]["command"], monkeypatch)
    assert plant.host == "0.0.0.0" and plant.vehicles is None and plant.port_offset == 0
    assert plant.truth == "sphere14"
    hosted = range(1, sphere14.n_agents + 1)
    listening = {i: plant.offboard_port + plant.port_offset + i - 1 for i in hosted}
    for i in hosted:
        svc = services[f"agent-{i}"]
        ns = parse_command(svc["command"], monkeypatch)
        assert ns.id == i and ns.swarm == "sphere14"
        assert ns.mavlink == f"udpout:plant:{listening[i]}"
        assert svc["depends_on"]["plant"] == {"condition": "service_healthy"}
        assert svc["healthcheck"]["test"][3:6] == ["follower", "--id", str(i)]
    assert len(set(listening.values())) == len(listening)


def test_depends_on_refers_to_services_with_healthchecks(committed):
    services = committed["services"]
    for name, svc in services.items():
        for dep, cond in svc.get("depends_on", {}).items():
            assert dep in services and dep != name, (name, dep)
            assert cond == {"condition": "service_healthy"}
            assert "healthcheck" in services[dep], dep
    for role in ("plant", "leader"):
        assert services[role]["healthcheck"]["test"][3] == role


def test_volumes_map_the_scenario_and_the_run_directory(committed, monkeypatch):
    services = committed["services"]
    for name, svc in services.items():
        cmd = svc["command"]
        paths = [a for a in cmd if a.startswith("/scenarios/")]
        for p in paths:
            src, dst, mode = next(v for v in svc["volumes"]
                                  if v.split(":")[1] == "/scenarios").split(":")
            assert mode == "ro"
            # relative to the compose file's directory, as docker compose resolves it
            assert (DOCKER_DIR / src / Path(p).name).resolve() == \
                (SCENARIOS / "sphere14.toml").resolve(), name
    rec = parse_command(services["recorder"]["command"], monkeypatch)
    assert rec.out == "/runs/sphere14/recording.mcap"
    assert "../runs:/runs" in services["recorder"]["volumes"]
    assert (DOCKER_DIR / "../runs").resolve() == (ROOT / "runs").resolve()
    mon = parse_command(services["monitor"]["command"], monkeypatch)
    assert mon.plain is True and mon.swarm == "sphere14"
    assert mon.scenario == "/scenarios/sphere14.toml"


def test_per_vehicle_plants_and_options(capsys, monkeypatch):
    doc = load_subset(generate(capsys, "scenarios/pentagon.toml", "--plant", "per-vehicle",
                               "--swarm", "pv", "--image", "reg.example/goalswap:1",
                               "--runs-dir", "/srv/runs", "--no-ga",
                               "--router-connect", "tcp/10.0.0.2:7447", "--publish-port", "0"))
    services = doc["services"]
    assert "plant" not in services and "ports" not in services["router"]
    assert services["router"]["command"][-2:] == ["--connect", "tcp/10.0.0.2:7447"]
    for i in range(1, 6):
        plant = parse_command(services[f"plant-{i}"]["command"], monkeypatch)
        agent = parse_command(services[f"agent-{i}"]["command"], monkeypatch)
        assert plant.vehicles == str(i) and plant.truth == "pv"
        assert agent.mavlink == f"udpout:plant-{i}:{14580 + i - 1}" and agent.no_ga
        assert set(services[f"agent-{i}"]["depends_on"]) == {"router", f"plant-{i}"}
        assert services[f"plant-{i}"]["healthcheck"]["test"][3:6] == ["plant", "--id", str(i)]
        assert services[f"agent-{i}"]["image"] == "reg.example/goalswap:1"
    assert "/srv/runs:/runs" in services["recorder"]["volumes"]


def test_split_swarm_and_real_px4(capsys, monkeypatch):
    doc = load_subset(generate(capsys, "scenarios/sphere14.toml", "--plant", "none",
                               "--mavlink-host", "px4host:24580", "--followers", "8-14",
                               "--no-leader", "--no-record", "--no-monitor"))
    services = doc["services"]
    assert set(services) == {"router"} | {f"agent-{i}" for i in range(8, 15)}
    ns = parse_command(services["agent-9"]["command"], monkeypatch)
    assert ns.mavlink == "udpout:px4host:24588"
    assert set(services["agent-9"]["depends_on"]) == {"router"}
    assert services["agent-9"]["extra_hosts"] == ["host.docker.internal:host-gateway"]


def test_published_mavlink_ports_are_the_agents_ports(capsys, monkeypatch, sphere14):
    shared = load_subset(generate(capsys, "scenarios/sphere14.toml", "--publish-mavlink"))
    plant = parse_command(shared["services"]["plant"]["command"], monkeypatch)
    lo, hi = plant.offboard_port, plant.offboard_port + sphere14.n_agents - 1
    assert shared["services"]["plant"]["ports"] == [f"{lo}-{hi}:{lo}-{hi}/udp"]
    per = load_subset(generate(capsys, "scenarios/pentagon.toml", "--plant", "per-vehicle",
                               "--publish-mavlink"))
    for i in range(1, 6):
        agent = parse_command(per["services"][f"agent-{i}"]["command"], monkeypatch)
        port = agent.mavlink.rsplit(":", 1)[1]
        assert per["services"][f"plant-{i}"]["ports"] == [f"{port}:{port}/udp"]


def test_up_and_compose_build_the_agent_command_alike(capsys, monkeypatch, pentagon):
    from ground.launch.agent_command import agent_command
    from ground.launch.up import Plan

    plan = Plan("scenarios/pentagon.toml", pentagon, Path("runs/x"), "sw", 7450, 20, False,
                True, True, "land", 1.5, ["--no-safety"])
    up_cmd = plan.commands()["agent3"]
    assert up_cmd == agent_command("scenarios/pentagon.toml", 3, "sw", "tcp/127.0.0.1:7450",
                                   "udpin:127.0.0.1:14562", on_exit="land", no_ga=True,
                                   extra=["--no-safety"])
    ns = parse_command(up_cmd, monkeypatch)
    assert (ns.scenario, ns.id, ns.swarm, ns.zenoh, ns.mavlink) == (
        "scenarios/pentagon.toml", 3, "sw", ["tcp/127.0.0.1:7450"], "udpin:127.0.0.1:14562")
    assert ns.on_exit == "land" and ns.no_ga and ns.no_safety
    doc = load_subset(generate(capsys, "scenarios/pentagon.toml", "--swarm", "sw"))
    compose_cmd = doc["services"]["agent-3"]["command"]
    assert compose_cmd == agent_command(f"{compose.SCENARIO_MOUNT}/pentagon.toml", 3, "sw",
                                        ROUTER_EP, "udpout:plant:14582")
    ns = parse_command(compose_cmd, monkeypatch)
    assert ns.on_exit == "hold" and not ns.no_ga and not ns.no_safety  # the agent's defaults


@pytest.mark.parametrize("args, message", [
    (["scenarios/missing.toml"], "missing.toml"),
    (["scenarios/sphere14.toml", "--followers", "0,3"], "--followers: id 0"),
    (["scenarios/sphere14.toml", "--followers", "x"], "--followers"),
    (["scenarios/sphere14.toml", "--swarm", "a/b"], "--swarm"),
    (["scenarios/sphere14.toml", "--swarm", "Big"], "lowercase"),
    (["scenarios/sphere14.toml", "--plant", "none"], "--mavlink-host"),
    (["scenarios/sphere14.toml", "--mavlink-host", "h"], "only for --plant none"),
    (["scenarios/sphere14.toml", "--router-connect", "10.0.0.2"], "--router-connect"),
    (["scenarios/sphere14.toml", "--plant", "none", "--mavlink-host", "h",
      "--publish-mavlink"], "--publish-mavlink"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, args, message):
    assert cli_main(["compose", *args]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    assert cap.err.count("\n") == 1 and cap.err.startswith("goalswap compose: error:")
    assert message in cap.err


def test_bad_scenario_content_names_the_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\ndim = 7\n')
    assert cli_main(["compose", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and err.count("\n") == 1


def _compose_clis() -> list[list[str]]:
    """Compose v2 (the docker plugin) and Debian's docker-compose 1.29, where installed."""
    out = []
    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"],
                                                 capture_output=True).returncode == 0:
        out.append(["docker", "compose"])
    if shutil.which("docker-compose"):
        out.append(["docker-compose"])
    return out


@pytest.mark.skipif(not _compose_clis(), reason="neither `docker compose` nor docker-compose")
@pytest.mark.parametrize("args", [["scenarios/sphere14.toml"],
                                  ["scenarios/pentagon.toml", "--network", "host",
                                   "--router", "goalswap", "--port-offset", "100"],
                                  ["scenarios/pentagon.toml", "--secure", "../secure-x"]])
def test_compose_config_accepts_the_file(capsys, tmp_path, args):
    """`config` validates the file against the compose schema, no engine needed."""
    f = tmp_path / "docker" / "docker-compose.yml"
    f.parent.mkdir()
    f.write_text(generate(capsys, *args, "--scenarios-dir", str(SCENARIOS), "--docker-dir",
                          str(DOCKER_DIR)))
    for cli in _compose_clis():
        r = subprocess.run([*cli, "-p", "goalswap-x", "-f", str(f), "config", "--quiet"],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, (cli, r.stderr)


# ---------------------------------------------------------------------- Dockerfile
def test_dockerfile_structure():
    text = (DOCKER_DIR / "Dockerfile").read_text()
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    froms = [ln for ln in lines if ln.startswith("FROM ")]
    assert froms == ["FROM ${BASE}"]
    assert "ARG BASE=python:3.11-slim" in lines  # the official image by default
    assert any(re.search(r"\bpip install /src\b", ln) for ln in lines)
    assert 'ENTRYPOINT ["goalswap"]' in lines
    assert 'VOLUME ["/runs"]' in lines
    users = [ln.split()[1] for ln in lines if ln.startswith("USER ")]
    assert users and users[-1] not in ("root", "0")
    # every COPY source exists in the build context and is not excluded by .dockerignore
    ignored = {ln.strip() for ln in (ROOT / ".dockerignore").read_text().splitlines()
               if ln.strip() and not ln.startswith("#")}
    assert {".venv", "runs", ".git", ".cache"} <= ignored  # .cache: the docker test's base
    copied = set()
    for ln in lines:
        if ln.startswith("COPY "):
            *srcs, _dst = ln.split()[1:]
            for s in srcs:
                assert (ROOT / s).exists(), s
                assert s not in ignored, s
                copied.add(s)
    # the packages pyproject installs, and what setuptools needs to build it
    assert {"pyproject.toml", "README.md", "agent", "gscommon", "sim_plant", "ground"} <= copied


# ---------------------------------------------------------------------- MAVLink topology
@pytest.mark.integration
def test_agent_style_udpout_reaches_a_plant_bound_on_all_interfaces(committed, monkeypatch):
    """The compose topology on loopback: the plant with the file's flags (plus a free port
    offset) binds 0.0.0.0; a client sends a heartbeat from an ephemeral port to the vehicle's
    offboard port, as ``--mavlink udpout:plant:PORT`` does, and the plant answers there."""
    from sim_plant.cli import _options
    from sim_plant.server import PlantServer

    off = free_udp_offset(14)
    cmd = committed["services"]["plant"]["command"]
    # the file's flags, with the scenario from the repo, no zenoh truth, free ports
    cmd = [str(SCENARIOS / "sphere14.toml") if a.startswith("/scenarios/") else a
           for a in cmd]
    truth_at = cmd.index("--truth")
    del cmd[truth_at:truth_at + 4]
    ns = parse_command([*cmd, "--port-offset", str(off), "--no-gcs"], monkeypatch)
    from gscommon.scenario import load_scenario
    server = PlantServer(load_scenario(ns.scenario), _options(ns, 14)).start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        vehicle = 5
        sock.connect(("127.0.0.1", ns.offboard_port + off + vehicle - 1))
        sock.settimeout(0.2)
        mav = mavlink.MAVLink(None, srcSystem=vehicle, srcComponent=191)
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        hb = mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                  mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)
        deadline = time.monotonic() + 5.0
        got = None
        while got is None and time.monotonic() < deadline:
            sock.send(hb)
            try:
                data = sock.recv(65535)
            except (TimeoutError, ConnectionRefusedError):
                continue
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == vehicle:
                    got = m
        assert got is not None, "the plant never answered the udpout client"
        assert got.autopilot == mavlink.MAV_AUTOPILOT_PX4
    finally:
        sock.close()
        server.stop()


_BIG_WRITER = """
import sys, types
from ground import cli
m = types.ModuleType("bigout")
def main(argv):
    for _ in range(64):
        sys.stdout.write("x" * 65536)
    return 0
m.main = main
sys.modules["bigout"] = m
cli.COMMANDS["big"] = ("bigout", "")
sys.exit(cli.main(["big"]))
"""


def test_a_reader_that_goes_away_ends_the_command_quietly():
    """``goalswap monitor --once | head -1`` and the like: a subcommand writing more than the
    pipe holds to a reader that left ends without a BrokenPipeError traceback, exit 141 as a
    shell reports for a writer killed by SIGPIPE."""
    import subprocess
    import sys

    from tests.conftest import ROOT

    p = subprocess.Popen([sys.executable, "-c", _BIG_WRITER], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert p.stdout is not None and p.stderr is not None
    p.stdout.read(10)
    p.stdout.close()  # as head does after its first line
    err = p.stderr.read().decode()
    assert p.wait(60) == 141, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err


# ---------------------------------------------------------------------- zenohd router
def test_zenohd_configs_parse_with_zenohs_parser_which_is_strict(tmp_path):
    import zenoh

    for name in (compose.ZENOHD_CONFIG, compose.ZENOHD_SECURE_CONFIG):
        conf = zenoh.Config.from_file(str(DOCKER_DIR / name))
        assert json.loads(conf.get_json("mode")) == "router"
        assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    typo = tmp_path / "typo.json5"
    typo.write_text((DOCKER_DIR / compose.ZENOHD_CONFIG).read_text()
                    .replace("multicast: {", "multicats: {"))
    with pytest.raises(zenoh.ZError):
        zenoh.Config.from_file(str(typo))


def _leaves(doc: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(doc, dict):
        out: dict[str, Any] = {}
        for k, v in doc.items():
            out |= _leaves(v, f"{prefix}/{k}" if prefix else k)
        return out
    return {prefix: doc}


def test_the_secure_zenohd_file_extends_the_plain_one():
    import zenoh

    # str(Config): the whole configuration as zenoh resolved it (defaults included)
    plain = _leaves(json.loads(str(zenoh.Config.from_file(
        str(DOCKER_DIR / compose.ZENOHD_CONFIG)))))
    secure = _leaves(json.loads(str(zenoh.Config.from_file(
        str(DOCKER_DIR / compose.ZENOHD_SECURE_CONFIG)))))
    assert set(plain) == set(secure)
    added = ("transport/link/tls/", "transport/auth/usrpwd/", "access_control/")
    differ = {k for k in plain if secure[k] != plain[k] and not k.startswith(added)}
    assert differ == {"listen/endpoints"}  # tcp/ -> tls/; everything else as in the plain
    assert secure["listen/endpoints"] == ["tls/0.0.0.0:7447"]
    tls = "transport/link/tls"
    assert secure[f"{tls}/enable_mtls"] is True
    assert secure["access_control/enabled"] is True
    assert secure["access_control/default_permission"] == "deny"
    assert secure["transport/auth/usrpwd/dictionary_file"] == "/secure/router/users"


def test_secure_zenohd_service_mounts_what_its_file_names(capsys, tmp_path):
    """Every file the secured zenohd configuration names lies in a mount of the router's
    part of a real profile; its access rules are the profile's router/acl.json5."""
    from ground.secure.init import init_profile

    prof = tmp_path / "secure"
    init_profile(prof, range(1, 6), swarm="pentagon", router_hosts=["router"])
    out = tmp_path / "docker"
    out.mkdir()
    doc = load_subset(generate(capsys, "scenarios/pentagon.toml", "--secure", "../secure",
                               "--docker-dir", str(DOCKER_DIR)))
    svc = doc["services"]["router"]
    conf = _leaves(json.loads(str(zenohd_config(svc))))
    mounts = {v.split(":")[1]: out / v.split(":")[0] for v in svc["volumes"]}
    assert all(v.endswith(":ro") for v in svc["volumes"])
    named = [v for k, v in conf.items() if isinstance(v, str) and v.startswith("/secure/")]
    assert len(named) >= 6
    for path in named:
        mount = max((m for m in mounts if path.startswith(m + "/") or path == m), key=len)
        host = mounts[mount] / Path(path).relative_to(mount)
        assert host.resolve().is_file(), path
    rules = json.loads((prof / "router" / "acl.json5").read_text())
    ns = zenohd_command(svc)
    assert [c.partition(":")[0] for c in ns.cfg] == ["access_control"]
    assert json.loads(ns.cfg[0].partition(":")[2]) == rules
    # every client dials the TLS listener
    for name, s in doc["services"].items():
        if name != "router":
            eps = [s["command"][i + 1] for i, a in enumerate(s["command"])
                   if a in ("--zenoh", "--zenoh-connect")]
            assert eps == ["tls/router:7447"], name


def test_host_network_puts_everything_on_loopback(capsys, monkeypatch):
    doc = load_subset(generate(capsys, "scenarios/pentagon.toml", "--network", "host",
                               "--publish-port", "17447", "--port-offset", "300"))
    services = doc["services"]
    assert all(s["network_mode"] == "host" and "ports" not in s for s in services.values())
    router = zenohd_command(services["router"])
    assert router.listen == ["tcp/127.0.0.1:17447"]
    plant = parse_command(services["plant"]["command"], monkeypatch)
    assert plant.host == "127.0.0.1" and plant.port_offset == 300
    assert plant.zenoh_connect == ["tcp/127.0.0.1:17447"] or \
        plant.zenoh_connect == "tcp/127.0.0.1:17447"
    for i in range(1, 6):
        agent = parse_command(services[f"agent-{i}"]["command"], monkeypatch)
        # the plant's offboard port of vehicle i with the offset
        assert agent.mavlink == f"udpout:127.0.0.1:{plant.offboard_port + 300 + i - 1}"
        assert agent.zenoh == ["tcp/127.0.0.1:17447"]
        assert set(services[f"agent-{i}"]["depends_on"]) == {"router", "plant"}
    goalswap_router = load_subset(generate(capsys, "scenarios/pentagon.toml", "--network",
                                           "host", "--router", "goalswap"))["services"]["router"]
    ns = parse_command(goalswap_router["command"], monkeypatch)
    assert ns.listen == ["tcp/127.0.0.1:7447"]
    hc = goalswap_router["healthcheck"]["test"]
    assert hc[hc.index("--zenoh") + 1] == "tcp/127.0.0.1:7447"


@pytest.mark.parametrize("args, message", [
    (["--secure", "s", "--network", "host"], "--router goalswap"),
    (["--secure", "s", "--router-connect", "tls/10.0.0.2:7447"], "--router goalswap"),
    (["--network", "host", "--publish-mavlink"], "--publish-mavlink"),
    (["--network", "host", "--publish-port", "0"], "--publish-port 0"),
    (["--port-offset", "60000"], "--port-offset"),
    (["--router-image", "a b"], "--router-image"),
])
def test_bad_router_and_network_options(capsys, args, message):
    assert cli_main(["compose", "scenarios/pentagon.toml", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


@pytest.mark.integration
def test_the_secure_zenohd_configuration_runs_in_zenohs_own_router(capsys, tmp_path):
    """No zenohd binary here: the router service's resolved configuration (file + command
    line), its /secure paths mapped to the mounted profile files, opens a router session
    of the same zenoh core (the access rules parse and load); a client with the profile
    opens a session through mutual TLS and user/password (`goalswap health router`), one
    without it is refused."""
    import zenoh

    from ground.secure.init import init_profile

    prof = tmp_path / "secure"
    init_profile(prof, range(1, 6), swarm="pentagon", router_hosts=["router"])
    doc = load_subset(generate(capsys, "scenarios/pentagon.toml", "--secure", str(prof),
                               "--docker-dir", str(DOCKER_DIR)))
    svc = doc["services"]["router"]
    text = str(zenohd_config(svc))
    mounts = {v.split(":")[1]: v.split(":")[0] for v in svc["volumes"]}
    for m, host in sorted(mounts.items(), key=lambda kv: -len(kv[0])):
        if m.startswith(compose.SECURE_MOUNT):
            text = text.replace(f'"{m}/', f'"{host}/').replace(f'"{m}"', f'"{host}"')
    assert '"/secure' not in text
    conf = zenoh.Config.from_json5(text)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ep = f"tls/127.0.0.1:{port}"
    conf.insert_json5("listen/endpoints", json.dumps([ep]))
    with zenoh.open(conf):
        for extra, want in ((["--secure", str(prof)], 0), ([], 1)):
            r = subprocess.run([sys.executable, "-m", "ground.cli", "health", "router",
                                "--swarm", "pentagon", "--zenoh", ep, "--timeout", "3",
                                *extra], capture_output=True, text=True, timeout=30, cwd=ROOT)
            assert r.returncode == want, (extra, r.stdout, r.stderr)
