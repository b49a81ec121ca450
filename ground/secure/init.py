"""``goalswap secure init``: create a profile directory (layout in gscommon/secure.py and
docs/deployment.md, "Security"): the CA, one certificate/key/password per role, the router's
user dictionary and access rules, one MAVLink 2 signing key per vehicle, and ``profile.json``
last (a directory without it is not a profile, so an interrupted init is never loaded)."""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import re
import secrets
from collections.abc import Sequence
from pathlib import Path

from ground.secure.acl import acl_json5
from ground.secure.files import make_dir, remove_tree, write_file
from ground.secure.pki import fingerprint, issue, make_ca
from gscommon.secure import (
    FIXED_ROLES,
    ROUTER,
    SCHEMA,
    Profile,
    SecureError,
    follower_role,
    load_profile,
)
from gscommon.validate import check_key_segment

__all__ = ["DEFAULT_ROUTER_HOSTS", "init_profile"]

DEFAULT_ROUTER_HOSTS = ("localhost", "127.0.0.1", "::1")
_LABEL = r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
_HOSTNAME = re.compile(rf"(?=.{{1,253}}$){_LABEL}(\.{_LABEL})*")
_PROFILE_PARTS = ("profile.json", "ca.pem", "ca.key", "roles", "router", "mavlink")


def _check_host(h: str) -> str:
    """A router host for the certificate: an IP address or a DNS name."""
    bare = h.strip().strip("[]")
    try:
        return str(ipaddress.ip_address(bare))
    except ValueError:
        pass
    if not _HOSTNAME.fullmatch(bare):
        raise SecureError(f"--router-host {h!r}: expected a host name or an IP address")
    return bare


def init_profile(out: Path, followers: Sequence[int], swarm: str = "default",
                 router_hosts: Sequence[str] = (), force: bool = False,
                 days: int = 365, now: dt.datetime | None = None) -> Profile:
    """Create the profile in ``out`` for these follower ids (vehicle i is flown by follower
    i); refuse to replace an existing profile unless ``force``."""
    try:
        check_key_segment(swarm)
    except ValueError as exc:
        raise SecureError(f"--swarm: {exc}") from None
    if not followers:
        raise SecureError("a profile needs at least one follower")
    hosts = list(dict.fromkeys([*DEFAULT_ROUTER_HOSTS, *(_check_host(h) for h in router_hosts)]))
    if (out / "profile.json").exists() and not force:
        raise SecureError(f"{out}: a profile exists already (replace it with --force: every "
                          "certificate, password and key changes)")
    if out.exists() and not out.is_dir():
        raise SecureError(f"{out}: exists and is not a directory")
    make_dir(out)
    for part in _PROFILE_PARTS:
        remove_tree(out / part)
    now = now or dt.datetime.now(dt.UTC)
    ca = make_ca(swarm, max(days, 3650), now)
    write_file(out / "ca.key", ca.key_pem, secret=True)
    write_file(out / "ca.pem", ca.cert_pem, secret=False)
    roles = [*FIXED_ROLES, *(follower_role(i) for i in followers)]
    make_dir(out / "roles")
    fps: dict[str, str] = {}
    users: list[str] = []
    for role in roles:
        d = make_dir(out / "roles" / role)
        leaf = issue(ca, role, swarm, days, now, server_hosts=hosts if role == ROUTER else ())
        write_file(d / "key.pem", leaf.key_pem, secret=True)
        write_file(d / "cert.pem", leaf.cert_pem, secret=False)
        password = secrets.token_urlsafe(24)  # [A-Za-z0-9_-]: never the dictionary's ':'
        write_file(d / "password", (password + "\n").encode(), secret=True)
        users.append(f"{role}:{password}")
        fps[role] = fingerprint(leaf.cert_pem)
    router = make_dir(out / "router")
    write_file(router / "users", ("\n".join(users) + "\n").encode(), secret=True)
    write_file(router / "acl.json5", acl_json5(swarm, followers).encode(), secret=False)
    mav = make_dir(out / "mavlink")
    for vid in followers:
        write_file(mav / f"vehicle-{vid}.key", (secrets.token_hex(32) + "\n").encode(),
                   secret=True)
    meta = {"schema": SCHEMA, "swarm": swarm, "followers": list(followers),
            "vehicles": list(followers), "roles": roles,
            "created": now.isoformat(timespec="seconds"), "router_hosts": hosts,
            "fingerprints": fps}
    write_file(out / "profile.json", (json.dumps(meta, indent=1) + "\n").encode(),
               secret=False)
    return load_profile(out)
