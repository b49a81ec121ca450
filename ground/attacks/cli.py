"""``goalswap attack``: replay issue 11's forged inputs and say what the swarm did.

    goalswap attack ENDPOINT --swarm NAME --scenario S [--port-offset N [--gcs]]
                    [--secure DIR [--as ROLE]] [--case NAME ...]
    goalswap attack --fly SCENARIO [--insecure] [--out RUN_DIR] [--case NAME ...]

The first form attacks a running swarm (yours: this is a test tool) at ENDPOINT; with
``--secure DIR`` the observer reads as the profile's ``monitor`` and ``--as ROLE`` plays
the zenoh rows with that role's credentials too (the insider). Without ``--port-offset``
the MAVLink rows are not run; the leader-token row needs the swarm's processes and is only
judged with ``--fly``. The second form starts ``goalswap up`` itself (secured unless
``--insecure``), replays every row into that one run and stops it.

Prints one line per play and a markdown table; exit 0 when nothing was obeyed, 1 when
something was, 2 for a bad option.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

from ground.attacks.observer import Observer
from ground.attacks.replay import Report, fly, replay
from ground.attacks.rows import CASES, OBEYED, Case, select
from ground.attacks.target import Target
from gscommon.keys import Keys
from gscommon.scenario import load_scenario
from gscommon.validate import OneLineParser, key_segment

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="goalswap attack",
                       description="Replay issue 11's forged inputs against a swarm and say, "
                                   "for each, whether it was obeyed or what rejected it.")
    ap.add_argument("endpoint", nargs="?", help="the swarm's router, e.g. tcp/127.0.0.1:7447")
    ap.add_argument("--fly", metavar="SCENARIO", help="start goalswap up on SCENARIO and "
                    "attack that run")
    ap.add_argument("--insecure", action="store_true", help="with --fly: an insecure swarm")
    ap.add_argument("--out", metavar="RUN_DIR", help="with --fly: the run directory")
    ap.add_argument("--swarm", type=key_segment, default="default")
    ap.add_argument("--scenario", help="the swarm's scenario TOML (with ENDPOINT)")
    ap.add_argument("--port-offset", type=int, default=None,
                    help="the vehicles' UDP port offset (MAVLink rows)")
    ap.add_argument("--gcs", action="store_true", help="the vehicles have GCS links")
    ap.add_argument("--secure", metavar="DIR", help="the swarm's secure profile")
    ap.add_argument("--as", dest="as_role", metavar="ROLE",
                    help="with --secure: also play as ROLE (e.g. follower-3)")
    ap.add_argument("--case", action="append", default=[],
                    help=f"only this attack (repeatable): {', '.join(c.name for c in CASES)}")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    cases = select(args.case)
    if args.fly:
        out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="attack-"))
        report = fly(args.fly, out, secure=not args.insecure, cases=cases)
    else:
        if not args.endpoint or not args.scenario:
            ap.error("give ENDPOINT and --scenario (or --fly SCENARIO)")
        if args.as_role and not args.secure:
            ap.error("--as ROLE needs --secure DIR")
        report = _attack_live(args, cases)
    print(report.text())
    if report.run_dir is not None:
        print(f"run directory: {report.run_dir}")
    return 1 if any(o.verdict == OBEYED for o in report.outcomes) or report.problems else 0


def _attack_live(args: argparse.Namespace, cases: list[Case]) -> Report:
    t0 = time.monotonic()
    keys = Keys(args.swarm)
    secure = Path(args.secure) if args.secure else None
    target = Target(args.endpoint, keys, load_scenario(args.scenario), args.port_offset,
                    args.gcs, secure)
    obs = Observer(keys, lambda: target.session("monitor" if secure else None))
    obs.connect(timeout_s=5.0)
    if args.as_role:  # the insider: every zenoh row as ROLE too
        cases = [c if not c.zenoh else _with_insider(c, args.as_role) for c in cases]
    try:
        report = Report(secure is not None, replay(target, obs, cases))
    finally:
        obs.close()
    report.wall_s = time.monotonic() - t0
    return report


def _with_insider(case: Case, role: str) -> Case:
    return dataclasses.replace(case, insiders=(role,))
