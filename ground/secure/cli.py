"""``goalswap secure``: the security profile of a swarm (docs/deployment.md, "Security").

    goalswap secure init DIR (--scenario S | --followers N) [--swarm NAME]
                             [--router-host H ...] [--days 365] [--force]
    goalswap secure show DIR            what is in it (roles, certificates, modes), no secret
    goalswap secure bundle DIR ROLE OUT the subset one host needs for ROLE (multi-host)

Nothing this command prints contains a secret (no key, password or signing key).
"""

from __future__ import annotations

import argparse
import datetime as dt
import stat
from pathlib import Path

from ground.secure.bundle import bundle_role
from ground.secure.init import init_profile
from gscommon.errors import GoalswapError
from gscommon.secure import Profile, SecureError, check_secret_mode, load_profile
from gscommon.validate import MAX_AGENTS, OneLineParser, count, key_segment

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="goalswap secure", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="action", required=True, metavar="init|show|bundle")
    init = sub.add_parser("init", help="create a profile (CA, certificates, passwords, "
                                       "MAVLink keys, the router's access rules)")
    init.add_argument("dir", help="profile directory to create")
    who = init.add_mutually_exclusive_group(required=True)
    who.add_argument("--scenario", help="scenario TOML: one follower per agent")
    who.add_argument("--followers", type=count(1, MAX_AGENTS, "a follower count"),
                     help="followers 1..N (when there is no scenario at hand)")
    init.add_argument("--swarm", type=key_segment, default="default",
                      help="swarm name, the key prefix gs/<swarm> (default)")
    init.add_argument("--router-host", action="append", default=[], metavar="H",
                      help="a host name or address clients dial the router at (repeatable; "
                           "localhost, 127.0.0.1 and ::1 always)")
    init.add_argument("--days", type=count(1, 3650, "a number of days"), default=365,
                      help="certificate lifetime (365)")
    init.add_argument("--force", action="store_true",
                      help="replace an existing profile (everything is re-issued)")
    show = sub.add_parser("show", help="what a profile holds (never its secrets)")
    show.add_argument("dir")
    bun = sub.add_parser("bundle", help="copy what one host running ROLE needs into OUT")
    bun.add_argument("dir")
    bun.add_argument("role", help="router | leader | ground | monitor | recorder | plant | "
                                  "follower-<id>")
    bun.add_argument("out", help="new directory to write the bundle into")
    return ap


def _mode_note(path: Path, secret: bool) -> str:
    if not path.exists():
        return "missing"
    mode = stat.S_IMODE(path.stat().st_mode)
    if not secret:
        return f"{mode:04o}"
    try:
        check_secret_mode(path)
    except SecureError:
        return f"{mode:04o} TOO OPEN"
    return f"{mode:04o}"


def _cert_line(p: Profile, role: str) -> str:
    from cryptography import x509

    cert_path = p.role_dir(role) / "cert.pem"
    if not cert_path.exists():
        return f"  {role:<14} (not in this copy)"
    cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
    left = (cert.not_valid_after_utc - dt.datetime.now(dt.UTC)).days
    fp = p.fingerprints.get(role, "?")[:16]
    key = _mode_note(p.role_dir(role) / "key.pem", True)
    pw = _mode_note(p.role_dir(role) / "password", True)
    return (f"  {role:<14} expires {cert.not_valid_after_utc:%Y-%m-%d} ({left} d)  "
            f"sha256 {fp}…  key {key}  password {pw}")


def show(p: Profile) -> list[str]:
    """The lines ``secure show`` prints (public facts and file modes only)."""
    lines = [f"profile {p.dir} (created {p.created}); swarm {p.swarm!r}",
             f"followers {', '.join(map(str, p.followers))}; router hosts "
             f"{', '.join(p.router_hosts)}",
             f"CA ca.pem {_mode_note(p.ca_path, False)}; ca.key "
             f"{_mode_note(p.dir / 'ca.key', True)}"
             + ("" if (p.dir / "ca.key").exists() else " (not here: issue/rotate elsewhere)"),
             "roles:"]
    lines += [_cert_line(p, r) for r in p.roles]
    r = p.dir / "router"
    lines.append(f"router: users {_mode_note(r / 'users', True)}, acl.json5 "
                 f"{_mode_note(r / 'acl.json5', False)}")
    mav = [f"{v}:{_mode_note(p.dir / 'mavlink' / f'vehicle-{v}.key', True)}"
           for v in p.vehicles]
    lines.append("MAVLink signing keys (vehicle:mode): " + ", ".join(mav))
    return lines


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.action == "init":
        if args.scenario is not None:
            from gscommon.scenario import load_scenario

            followers = list(range(1, load_scenario(args.scenario).n_agents + 1))
        else:
            followers = list(range(1, args.followers + 1))
        p = init_profile(Path(args.dir), followers, swarm=args.swarm,
                         router_hosts=args.router_host, force=args.force, days=args.days)
        print(f"goalswap secure: profile for swarm {p.swarm!r} ({len(p.followers)} followers) "
              f"in {p.dir}; keep {p.dir / 'ca.key'} offline in production. Use it with "
              f"--secure {p.dir} on every command.")
        return 0
    if args.action == "show":
        print("\n".join(show(load_profile(args.dir))))
        return 0
    if args.action == "bundle":
        out = bundle_role(load_profile(args.dir), args.role, Path(args.out))
        print(f"goalswap secure: {args.role}'s bundle in {out}: copy it to that host "
              f"(scp -rp keeps the modes) and run with --secure {out}")
        return 0
    raise GoalswapError(f"unknown action {args.action!r}")  # pragma: no cover - argparse


if __name__ == "__main__":  # pragma: no cover
    import sys
    sys.exit(main())
