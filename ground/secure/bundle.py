"""``goalswap secure bundle``: the subset of a profile one host needs for one role. The
bundle is itself a profile directory (``--secure OUT`` works on that host) holding the
public ``profile.json`` and ``ca.pem``, the role's own certificate, key and password, and:
for the router its user dictionary and access rules; for follower i the MAVLink key of
vehicle i; for the plant every vehicle's key. Never the CA key or another role's secrets."""

from __future__ import annotations

import json
from pathlib import Path

from ground.secure.files import copy_file, make_dir, write_file
from gscommon.secure import PLANT, ROUTER, Profile, SecureError

__all__ = ["bundle_role"]


def _vehicles_of(p: Profile, role: str) -> list[int]:
    if role == PLANT:
        return list(p.vehicles)
    if role.startswith("follower-"):
        return [int(role.removeprefix("follower-"))]
    return []


def bundle_role(p: Profile, role: str, out: Path) -> Path:
    """Write ``role``'s bundle into the new directory ``out``."""
    p.role(role)  # the role exists and its files are there and private
    if out.exists() and any(out.iterdir()):
        raise SecureError(f"{out}: exists and is not empty (a bundle goes into a new "
                          "directory)")
    make_dir(out)
    meta = dict(p.meta)
    meta["bundle_of"] = role
    write_file(out / "profile.json", (json.dumps(meta, indent=1) + "\n").encode(), False)
    copy_file(p.ca_path, out / "ca.pem")
    src, dst = p.role_dir(role), make_dir(out / "roles" / role)
    for name in ("cert.pem", "key.pem", "password"):
        copy_file(src / name, dst / name)
    if role == ROUTER:
        make_dir(out / "router")
        for name in ("users", "acl.json5"):
            copy_file(p.dir / "router" / name, out / "router" / name)
    vehicles = _vehicles_of(p, role)
    if vehicles:
        make_dir(out / "mavlink")
        for v in vehicles:
            copy_file(p.mavlink_key_path(v), out / "mavlink" / f"vehicle-{v}.key")
    return out
