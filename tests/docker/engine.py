"""A docker engine for tests/docker: the running one, or a private ``dockerd`` of our own.

* :func:`tools` finds ``dockerd``, the ``docker`` client, a compose (the v2 plugin, else
  Debian's ``docker-compose`` 1.29) and ``debootstrap``; as root with apt it installs
  ``docker.io docker-compose debootstrap`` when one is missing.
* :class:`PrivateDockerd` runs ``dockerd`` with its own socket, data root, exec root and
  pidfile under a temporary directory, ``--bridge none --iptables=false`` (the swarm uses
  host networking, so no ``docker0`` and no NAT rules are needed), and on :meth:`stop`
  stops it by the pid in its pidfile, unmounts what it left, deletes its directory and a
  ``docker0`` bridge if one appeared, and reports anything left (processes, mounts,
  interfaces, iptables rules).
* :func:`ensure_base` tags a Debian bookworm base built with ``debootstrap`` (no image
  registry is needed): the rootfs tarball is cached under ``.cache/docker-base/`` of the
  checkout (gitignored, dockerignored), so only the first run on a machine builds it.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CACHE = Path(os.environ.get("GOALSWAP_DOCKER_CACHE", ROOT / ".cache" / "docker-base"))
SUITE = "bookworm"
# what the Dockerfile needs of a Debian base: Python + pip, CAs for PyPI, useradd (passwd)
BASE_PACKAGES = ("python3", "python3-venv", "python3-pip", "ca-certificates", "passwd")
APT_PACKAGES = ("docker.io", "docker-compose", "debootstrap")
HOST_CA = Path("/etc/ssl/certs/ca-certificates.crt")


class EngineUnavailable(Exception):
    """The engine cannot run here (the one-line reason a test skips with)."""


def _run(cmd: Sequence[str], timeout: float, env: dict[str, str] | None = None,
         check: bool = True) -> subprocess.CompletedProcess[str]:
    p = subprocess.run(list(cmd), capture_output=True, text=True, timeout=timeout, env=env)
    if check and p.returncode != 0:
        tail = (p.stderr or p.stdout).strip().splitlines()[-5:]
        raise RuntimeError(f"{' '.join(cmd[:4])} ... exit {p.returncode}: " + " | ".join(tail))
    return p


@dataclass(frozen=True)
class Tools:
    docker: str
    dockerd: str
    compose: tuple[str, ...]  # ("docker", "compose") or ("docker-compose",)
    debootstrap: str


def _compose(docker: str | None) -> tuple[str, ...] | None:
    if docker is not None:
        p = subprocess.run([docker, "compose", "version"], capture_output=True, timeout=20)
        if p.returncode == 0:
            return (docker, "compose")
    v1 = shutil.which("docker-compose")
    return (v1,) if v1 else None


def tools(install: bool = True) -> Tools:
    """The programs the test needs; apt-get installs the missing ones (root, Debian)."""
    def find() -> tuple[str | None, str | None, tuple[str, ...] | None, str | None]:
        docker = shutil.which("docker")
        return (docker, shutil.which("dockerd"), _compose(docker), shutil.which("debootstrap"))

    docker, dockerd, compose, deboot = find()
    if None in (docker, dockerd, compose, deboot) and install:
        if os.geteuid() != 0 or not shutil.which("apt-get"):
            raise EngineUnavailable("no dockerd/compose/debootstrap and no root apt-get to "
                                    "install docker.io docker-compose debootstrap")
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        inst = ["apt-get", "install", "-y", "-q", *APT_PACKAGES]
        if subprocess.run(inst, capture_output=True, env=env, timeout=600).returncode != 0:
            _run(["apt-get", "update", "-q"], 600, env)
            _run(inst, 900, env)
        docker, dockerd, compose, deboot = find()
    if docker is None or dockerd is None or compose is None or deboot is None:
        raise EngineUnavailable("docker, dockerd, a compose or debootstrap is missing")
    return Tools(docker, dockerd, compose, deboot)


def host_state() -> dict[str, list[str]]:
    """What a daemon could leave behind: interfaces, iptables rules (filter and nat)."""
    links = _run(["ip", "-o", "link", "show"], 10).stdout
    state = {"links": sorted(re.findall(r"^\d+: ([^:@]+)", links, re.M))}
    for table in ("filter", "nat"):
        if shutil.which("iptables"):
            p = _run(["iptables", "-t", table, "-S"], 10, check=False)
            state[f"iptables-{table}"] = p.stdout.splitlines() if p.returncode == 0 else []
    return state


class PrivateDockerd:
    """``dockerd`` on a socket, data root, exec root and pidfile of its own."""

    def __init__(self, t: Tools) -> None:
        self.tools = t
        # short path: unix socket paths are limited to 108 bytes
        self.dir = Path(tempfile.mkdtemp(prefix="gs-dockerd-", dir="/tmp"))
        self.sock = self.dir / "docker.sock"
        self.pidfile = self.dir / "docker.pid"
        self.log = self.dir / "dockerd.log"
        self.proc: subprocess.Popen[bytes] | None = None
        self.before = host_state()

    @property
    def host(self) -> str:
        return f"unix://{self.sock}"

    def start(self, timeout_s: float = 60.0) -> None:
        cmd = [self.tools.dockerd, "--host", self.host, "--data-root", str(self.dir / "data"),
               "--exec-root", str(self.dir / "exec"), "--pidfile", str(self.pidfile),
               "--bridge", "none", "--iptables=false", "--ip6tables=false",
               "--ip-masq=false"]
        with open(self.log, "wb") as log:
            self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                         start_new_session=True)
        t_end = time.monotonic() + timeout_s
        env = dict(os.environ, DOCKER_HOST=self.host)
        while time.monotonic() < t_end:
            if self.proc.poll() is not None:
                raise EngineUnavailable("dockerd exited at start: " + self._last_error())
            p = subprocess.run([self.tools.docker, "info", "--format", "{{.ServerVersion}}"],
                               capture_output=True, env=env, timeout=20)
            if p.returncode == 0:
                return
            time.sleep(0.3)
        raise EngineUnavailable(f"dockerd not answering after {timeout_s:.0f} s: "
                                + self._last_error())

    def _last_error(self) -> str:
        lines = self.log.read_text(errors="replace").splitlines() if self.log.exists() else []
        bad = [ln for ln in lines if "level=error" in ln or "level=fatal" in ln] or lines
        return bad[-1][:200] if bad else "(no log)"

    def stop(self) -> list[str]:
        """Stop it by its pid, clean up; return what is left (empty: nothing)."""
        self._terminate()
        left = [f"process {p}: {c[:80]}" for p, c in _procs_under(self.dir)]
        for _, mnt in sorted(_mounts_under(self.dir), reverse=True):
            subprocess.run(["umount", "-l", mnt], capture_output=True, timeout=20)
        left += [f"mount {m}" for _, m in _mounts_under(self.dir)]
        after = host_state()
        if "docker0" in after["links"] and "docker0" not in self.before["links"]:
            subprocess.run(["ip", "link", "delete", "docker0"], capture_output=True, timeout=10)
            after = host_state()
        shutil.rmtree(self.dir, ignore_errors=True)
        if self.dir.exists():
            left.append(f"directory {self.dir}")
        for key, was in self.before.items():
            new = sorted(set(after.get(key, [])) - set(was))
            left += [f"{key}: {x}" for x in new]
        return left

    def _terminate(self) -> None:
        """SIGTERM to the pid in the pidfile (the daemon stops its containers and its
        containerd), SIGKILL after 30 s."""
        pid = None
        if self.pidfile.exists():
            pid = int(self.pidfile.read_text().strip() or 0) or None
        if pid is None and self.proc is not None:
            pid = self.proc.pid
        if pid is not None:
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            t_end = time.monotonic() + 30
            while _alive(pid) and time.monotonic() < t_end:
                if self.proc is not None and self.proc.pid == pid:
                    self.proc.poll()
                time.sleep(0.2)
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        if self.proc is not None:
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie child counts as gone
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (OSError, IndexError):
        return False


def _procs_under(d: Path) -> list[tuple[int, str]]:
    out = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            cmd = (p / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if str(d) in cmd and _alive(int(p.name)):
            out.append((int(p.name), cmd))
    return out


def _mounts_under(d: Path) -> list[tuple[int, str]]:
    lines = Path("/proc/self/mounts").read_text().splitlines()
    return [(n, ln.split()[1]) for n, ln in enumerate(lines)
            if len(ln.split()) > 1 and ln.split()[1].startswith(str(d))]


def debian_mirror() -> str:
    """The Debian mirror apt is configured with (deb822 or one-line sources)."""
    srcs = [Path("/etc/apt/sources.list"), *sorted(Path("/etc/apt/sources.list.d").glob("*"))]
    for f in srcs:
        try:
            text = f.read_text()
        except OSError:
            continue
        for m in re.finditer(r"^(?:URIs:\s*|deb\s+(?:\[[^\]]*\]\s+)?)(\S+)", text, re.M):
            uri = m.group(1)
            if "security" not in uri:
                return uri
    return "http://deb.debian.org/debian"


def base_tarball() -> Path:
    key = hashlib.sha256(" ".join((SUITE, *BASE_PACKAGES)).encode()).hexdigest()[:10]
    return CACHE / f"{SUITE}-python3-{key}.tar"


def build_base_tarball(t: Tools, out: Path) -> None:
    """debootstrap a minimal bookworm with Python and pip: the host's CA bundle (so pip
    reaches the index through whatever TLS the host trusts), no EXTERNALLY-MANAGED marker
    (the image installs with pip into the system Python, as the official image does)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="gs-rootfs-", dir=out.parent) as tmp:
        rootfs = Path(tmp) / "rootfs"
        _run([t.debootstrap, "--variant=minbase", "--include=" + ",".join(BASE_PACKAGES),
              SUITE, str(rootfs), debian_mirror()], 900)
        if HOST_CA.exists():
            shutil.copyfile(HOST_CA, rootfs / "etc/ssl/certs/ca-certificates.crt")
        for marker in rootfs.glob("usr/lib/python3*/EXTERNALLY-MANAGED"):
            marker.unlink()
        for junk in ("var/cache/apt/archives", "var/lib/apt/lists"):
            for f in (rootfs / junk).glob("*"):
                if f.is_file():
                    f.unlink()
        part = out.with_suffix(".part")
        _run(["tar", "-C", str(rootfs), "--numeric-owner", "-cf", str(part), "."], 300)
        part.rename(out)


def ensure_base(t: Tools, env: dict[str, str], tag: str) -> tuple[str, float]:
    """``tag`` present in the engine: from the cached tarball, built first if missing.
    Returns (how, seconds spent)."""
    t0 = time.monotonic()
    have = subprocess.run([t.docker, "image", "inspect", tag], capture_output=True, env=env,
                          timeout=30).returncode == 0
    if have:
        return "present", 0.0
    tar = base_tarball()
    how = "cached"
    if not tar.exists():
        build_base_tarball(t, tar)
        how = "debootstrap"
    _run([t.docker, "import", str(tar), tag], 300, env)
    return how, time.monotonic() - t0
