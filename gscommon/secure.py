"""The security profile a secured swarm runs with (``goalswap secure init DIR``), read side.

A profile directory holds a CA, one certificate + key + zenoh password per role, the router's
user dictionary and access-control section, and one MAVLink 2 signing key per vehicle (the
layout is in docs/deployment.md, "Security"; ``ground/secure`` writes it). Every process of a
secured swarm loads the profile with :func:`load_profile`, takes its own role's
:class:`RoleCreds` and hands :meth:`RoleCreds.zenoh_inserts` to its zenoh configuration
(``agent/runtime/zsession.open_session(creds=...)``; the plant inserts them itself).

Pure but for reading files: no zenoh here (the pairs are zenoh's config keys and JSON5
values). Loading checks what a mistake would otherwise turn into a silent weakness or an
obscure TLS error later: the schema, that every file the role needs exists, and that no
secret file (private keys, passwords, the router's dictionary, MAVLink keys) is readable by
group or others — a copied profile that lost its modes is refused with the file named.
"""

from __future__ import annotations

import argparse
import json
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gscommon.errors import GoalswapError

__all__ = [
    "FIXED_ROLES",
    "GROUND",
    "LEADER",
    "MONITOR",
    "PLANT",
    "RECORDER",
    "ROUTER",
    "SCHEMA",
    "Profile",
    "RoleCreds",
    "SecureError",
    "add_secure_argument",
    "check_secret_mode",
    "creds_from",
    "follower_role",
    "load_profile",
    "resolve_secure",
    "router_link_key",
    "router_link_refusal",
    "secure_endpoints",
]

SCHEMA = "goalswap.secure/1"
ROUTER, LEADER, GROUND, MONITOR, RECORDER, PLANT = (
    "router", "leader", "ground", "monitor", "recorder", "plant")
FIXED_ROLES = (ROUTER, LEADER, GROUND, MONITOR, RECORDER, PLANT)
DEFAULT_SECURE_ROUTER = "tls/127.0.0.1:7447"


class SecureError(GoalswapError):
    """A profile that cannot be used as it is (the message names the file and the problem)."""


def follower_role(agent_id: int) -> str:
    """The role name (certificate CN and zenoh user) of follower ``agent_id``."""
    return f"follower-{int(agent_id)}"


def router_link_key(swarm: str, zid: str) -> str:
    """The liveliness token a router of ``swarm`` holds so that the routers it links with
    can tell that the link passes data (agent/runtime/router_links.py); outside
    ``gs/<swarm>/`` so that no client (monitor, recorder) sees it."""
    return f"gs-link/{swarm}/{zid}"


def router_link_refusal(acl: dict[str, Any], where: Path | str) -> str | None:
    """Why a router running access rules ``acl`` would refuse everything on a link it
    dialled itself (``--connect``), or None. On that link zenoh knows the other router's
    certificate CN but no zenoh user (only the accepting side learns one), so a policy
    must apply to a subject that names CN ``router`` and no user name. Profiles made
    before the fix asked for the user too: the link came up and passed nothing."""
    if not acl.get("enabled", False):
        return None
    subjects = acl.get("subjects", [])
    ok = set()
    for sub in subjects if isinstance(subjects, list) else []:
        if not isinstance(sub, dict):
            continue
        cns = sub.get("cert_common_names")
        if (cns is None or ROUTER in cns) and not sub.get("usernames"):
            ok.add(sub.get("id"))
    policies = acl.get("policies", [])
    for pol in policies if isinstance(policies, list) else []:
        if isinstance(pol, dict) and ok.intersection(pol.get("subjects", [])):
            return None
    return (f"{where}: no access rule applies to another router on a link this router "
            "dials (--connect): zenoh knows that router's certificate name but no user "
            "name there, so a subject must name cert_common_names ['router'] without "
            "'usernames'; the link would come up and pass nothing. Make the profile again "
            "(goalswap secure init --force, then re-bundle) or fix that subject")


def check_secret_mode(path: Path) -> None:
    """Refuse a secret file that group or others may read or write (or that is not a
    regular file): a key readable by every local user is not a secret."""
    try:
        st = path.stat()
    except OSError as exc:
        raise SecureError(f"{path}: cannot read it: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise SecureError(f"{path}: not a regular file")
    if st.st_mode & 0o077:
        raise SecureError(f"{path}: a secret readable by group or others (mode "
                          f"{stat.S_IMODE(st.st_mode):04o}); chmod 600 {path}")


def _read_secret(path: Path) -> str:
    check_secret_mode(path)
    try:
        text = path.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise SecureError(f"{path}: cannot read it: {getattr(exc, 'strerror', None) or exc}") \
            from None
    if not text:
        raise SecureError(f"{path}: empty")
    return text


def _need(path: Path, what: str) -> Path:
    if not path.is_file():
        raise SecureError(f"{path}: missing ({what}); was the profile made with "
                          "`goalswap secure init` (or bundled for this role)?")
    return path


def _j(value: object) -> str:
    return json.dumps(value)


@dataclass(frozen=True)
class RoleCreds:
    """One role's credentials: the files its zenoh session needs and its zenoh user.

    ``password`` is read (and its mode checked) when the creds are made; it is kept out of
    ``repr`` so that logging the object shows no secret."""

    role: str
    ca_path: Path
    cert_path: Path
    key_path: Path
    user: str
    password_path: Path
    password: str = field(repr=False)
    users_path: Path | None = None  # router only: the zenoh user dictionary
    acl_path: Path | None = None  # router only: the access_control section (JSON5)

    def zenoh_inserts(self, mode: str) -> list[tuple[str, str]]:
        """(config key, JSON5 value) pairs for a zenoh session of this role in ``mode``:
        TLS with this role's certificate (mutual TLS), user/password; a router also gets
        its listening certificate, the user dictionary and the access-control rules."""
        tls = "transport/link/tls"
        out = [
            (f"{tls}/root_ca_certificate", _j(str(self.ca_path))),
            (f"{tls}/enable_mtls", "true"),
            (f"{tls}/connect_certificate", _j(str(self.cert_path))),
            (f"{tls}/connect_private_key", _j(str(self.key_path))),
            ("transport/auth/usrpwd/user", _j(self.user)),
            ("transport/auth/usrpwd/password", _j(self.password)),
        ]
        if mode == "router":
            if self.users_path is None or self.acl_path is None:
                raise SecureError(f"role {self.role!r} cannot run a router (only the router "
                                  "role has the user dictionary and the access rules)")
            try:
                acl = self.acl_path.read_text(encoding="utf-8")
            except OSError as exc:
                raise SecureError(f"{self.acl_path}: cannot read it: "
                                  f"{exc.strerror or exc}") from None
            out += [
                (f"{tls}/listen_certificate", _j(str(self.cert_path))),
                (f"{tls}/listen_private_key", _j(str(self.key_path))),
                ("transport/auth/usrpwd/dictionary_file", _j(str(self.users_path))),
                ("access_control", acl),
            ]
        return out


@dataclass(frozen=True)
class Profile:
    """A loaded profile directory (public facts only; secrets are read per role)."""

    dir: Path
    swarm: str
    followers: tuple[int, ...]
    vehicles: tuple[int, ...]
    roles: tuple[str, ...]
    router_hosts: tuple[str, ...]
    fingerprints: dict[str, str]
    created: str
    meta: dict[str, Any] = field(repr=False, default_factory=dict)

    @property
    def ca_path(self) -> Path:
        return self.dir / "ca.pem"

    def role_dir(self, role: str) -> Path:
        return self.dir / "roles" / role

    def role(self, name: str) -> RoleCreds:
        """``name``'s credentials, checked (files present, secrets 0600)."""
        if name not in self.roles:
            raise SecureError(f"{self.dir / 'profile.json'}: no role {name!r} in this profile "
                              f"(it has {', '.join(self.roles)})")
        d = self.role_dir(name)
        key = _need(d / "key.pem", f"the {name} private key")
        check_secret_mode(key)
        pw_path = _need(d / "password", f"the {name} zenoh password")
        users = acl = None
        if name == ROUTER:
            users = _need(self.dir / "router" / "users", "the router's user dictionary")
            check_secret_mode(users)
            acl = _need(self.dir / "router" / "acl.json5", "the router's access rules")
        return RoleCreds(role=name, ca_path=_need(self.ca_path, "the CA certificate"),
                         cert_path=_need(d / "cert.pem", f"the {name} certificate"),
                         key_path=key, user=name, password_path=pw_path,
                         password=_read_secret(pw_path), users_path=users, acl_path=acl)

    def mavlink_key_path(self, vehicle_id: int) -> Path:
        """The MAVLink 2 signing key file of vehicle ``vehicle_id`` (checked 0600)."""
        if int(vehicle_id) not in self.vehicles:
            raise SecureError(f"{self.dir / 'profile.json'}: no vehicle {vehicle_id} in this "
                              f"profile (vehicles {', '.join(map(str, self.vehicles))})")
        p = _need(self.dir / "mavlink" / f"vehicle-{int(vehicle_id)}.key",
                  f"vehicle {vehicle_id}'s MAVLink signing key")
        check_secret_mode(p)
        return p


def _ids(meta: dict[str, Any], name: str, where: Path) -> tuple[int, ...]:
    v = meta.get(name)
    if not isinstance(v, list) or not all(isinstance(x, int) and not isinstance(x, bool)
                                          and x > 0 for x in v):
        raise SecureError(f"{where}: {name!r}: expected a list of positive ids")
    return tuple(v)


def _strs(meta: dict[str, Any], name: str, where: Path) -> tuple[str, ...]:
    v = meta.get(name, [])
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise SecureError(f"{where}: {name!r}: expected a list of strings")
    return tuple(v)


def load_profile(path: str | os.PathLike[str]) -> Profile:
    """Read and check ``path``/profile.json (the public description of the profile)."""
    d = Path(path)
    where = d / "profile.json"
    if not d.is_dir():
        raise SecureError(f"--secure {d}: not a directory (create one with "
                          f"`goalswap secure init {d} --scenario S`)")
    try:
        meta = json.loads(where.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SecureError(f"{where}: cannot read it: {exc.strerror or exc} (create the "
                          f"profile with `goalswap secure init {d} --scenario S`)") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise SecureError(f"{where}: not JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("schema") != SCHEMA:
        found = meta.get("schema") if isinstance(meta, dict) else type(meta).__name__
        raise SecureError(f"{where}: 'schema': expected {SCHEMA!r}, found {found!r}")
    swarm = meta.get("swarm")
    if not isinstance(swarm, str) or not swarm:
        raise SecureError(f"{where}: 'swarm': expected the swarm name")
    fps = meta.get("fingerprints", {})
    if not isinstance(fps, dict) or not all(isinstance(v, str) for v in fps.values()):
        raise SecureError(f"{where}: 'fingerprints': expected {{role: sha256}}")
    return Profile(dir=d, swarm=swarm, followers=_ids(meta, "followers", where),
                   vehicles=_ids(meta, "vehicles", where), roles=_strs(meta, "roles", where),
                   router_hosts=_strs(meta, "router_hosts", where), fingerprints=dict(fps),
                   created=str(meta.get("created", "")), meta=meta)


def secure_endpoints(endpoints: list[str] | None, option: str = "--zenoh") -> list[str]:
    """The endpoints of a secured session: ``tls/...`` only (default
    ``tls/127.0.0.1:7447``); a plain ``tcp/`` (or any non-TLS) endpoint is an error naming
    it and ``--secure``: credentials must never travel over an unencrypted link."""
    eps = list(endpoints or [DEFAULT_SECURE_ROUTER])
    for ep in eps:
        if not ep.startswith("tls/"):
            raise SecureError(f"{option} {ep} with --secure: a secured swarm talks TLS only; "
                              f"use tls/{ep.partition('/')[2] or '127.0.0.1:7447'}")
    return eps


def add_secure_argument(ap: argparse.ArgumentParser, role: str) -> None:
    """The ``--secure DIR`` option every command has (``role``: the role it runs as)."""
    ap.add_argument("--secure", metavar="DIR", default=None,
                    help=f"security profile (goalswap secure init): mutual TLS and the "
                         f"credentials of role {role}; endpoints are then tls/HOST:PORT "
                         f"(default {DEFAULT_SECURE_ROUTER})")


def creds_from(secure_dir: str | os.PathLike[str] | None, role: str) -> RoleCreds | None:
    """``role``'s credentials from the profile in ``secure_dir`` (None without one)."""
    if secure_dir is None:
        return None
    return load_profile(secure_dir).role(role)


def resolve_secure(ap: argparse.ArgumentParser, args: argparse.Namespace, role: str,
                   attr: str = "zenoh", option: str = "--zenoh",
                   insecure_default: str = "tcp/127.0.0.1:7447") -> RoleCreds | None:
    """After ``ap.parse_args``: with ``--secure DIR``, ``role``'s credentials and the
    endpoints in ``args.<attr>`` checked to be TLS (default ``tls/127.0.0.1:7447``);
    without, the endpoints default to ``insecure_default``. A bad profile or endpoint is
    ``ap.error`` (one line, exit 2). Sets ``args.creds`` too."""
    args.creds = None
    if args.secure is None:
        setattr(args, attr, getattr(args, attr) or [insecure_default])
        return None
    if getattr(args, "mode", "client") == "peer":
        ap.error("--mode peer with --secure: a secured session is a client of the router, "
                 "which enforces the access rules")
    try:
        args.creds = creds_from(args.secure, role)
        setattr(args, attr, secure_endpoints(getattr(args, attr), option))
    except SecureError as exc:
        ap.error(str(exc))
    return args.creds
