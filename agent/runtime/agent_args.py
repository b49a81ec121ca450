"""The command line of ``goalswap agent`` (agent/runtime/main.py runs what it returns)."""

from __future__ import annotations

import argparse
import logging

from agent.runtime.impair import ImpairError, ImpairSpec, parse_impair
from agent.runtime.vehicle import VehicleLinkError, parse_url
from agent.runtime.zsession import DEFAULT_ROUTER
from gscommon.errors import GoalswapError
from gscommon.keys import MAX_AGENT_ID
from gscommon.mavsign import SigningKeyError, load_key
from gscommon.scenario import Scenario, load_scenario
from gscommon.secure import add_secure_argument, follower_role, load_profile, secure_endpoints
from gscommon.validate import (
    BEACON_DEFAULT_HZ,
    BEACON_RATE_HZ,
    CONTROL_RATE_HZ,
    OneLineParser,
    count,
    key_segment,
    number,
)

__all__ = ["parse_agent_args"]

DESCRIPTION = "goalswap agent SCENARIO --id I: one follower as a standalone asyncio process."


# what each option may be (gscommon/validate.py has the reasons for the bounds)
_RATE = number(*CONTROL_RATE_HZ, unit="Hz", what="a control rate")
_BEACON = number(*BEACON_RATE_HZ, unit="Hz", what="a beacon rate")
_STALE_MS = number(1.0, 10000.0, unit="ms", what="a sample age")
STALE_DEFAULT_MS = 50.0
_LEADER_LOSS_S = number(0.0, 3600.0, lo_open=True, unit="s", what="seconds")


def _impair(text: str) -> ImpairSpec:
    try:
        return parse_impair(text)
    except ImpairError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _secure(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``--secure DIR``: this follower's zenoh credentials (``args.creds``, None without a
    profile), tls/ endpoints, and its vehicle's MAVLink signing key from the profile unless
    ``--mavlink-key`` names one (``args.mavlink_key``: the key file, read by the MAVLink
    link's option)."""
    args.creds = None
    if args.secure is None:
        return
    if args.mode == "peer":
        ap.error("--mode peer with --secure: a secured follower is a client of the router, "
                 "which enforces the access rules")
    try:
        profile = load_profile(args.secure)
        args.creds = profile.role(follower_role(args.id))
        args.zenoh = secure_endpoints(args.zenoh)
        if getattr(args, "mavlink_key", None) is None:
            args.mavlink_key = str(profile.mavlink_key_path(args.id))
    except GoalswapError as exc:
        ap.error(str(exc))


def parse_agent_args(argv: list[str] | None = None) -> tuple[Scenario, argparse.Namespace]:
    """The command line of ``goalswap agent`` (logging configured, scenario loaded and the
    id checked against it; argparse errors exit 2 naming the bad option)."""
    ap = OneLineParser(prog="goalswap agent", description=DESCRIPTION)
    ap.add_argument("scenario")
    ap.add_argument("--id", type=count(1, MAX_AGENT_ID, "an agent id"), required=True,
                    help="follower id 1..N (starts in slot id)")
    ap.add_argument("--zenoh", action="append", default=None,
                    help=f"zenoh endpoint to connect to (repeatable; default {DEFAULT_ROUTER})")
    ap.add_argument("--mode", choices=("client", "peer"), default="client",
                    help="zenoh mode (client of a router, default; or peer)")
    ap.add_argument("--listen", action="append", default=[], help="listen endpoint (peer mode)")
    add_secure_argument(ap, "follower-<id>")
    ap.add_argument("--mavlink", default=None,
                    help="vehicle URL (default udpin:127.0.0.1:<14540+id-1>, PX4 SITL's "
                         "offboard link of instance id-1)")
    ap.add_argument("--mavlink-key", default=None, metavar="FILE",
                    help="MAVLink 2 signing key of the vehicle (64 hex digits, 32 bytes or a "
                         "passphrase, as the plant's --signing-key): sign every frame, accept "
                         "only signed frames from the vehicle")
    ap.add_argument("--swarm", type=key_segment, default="default",
                    help="swarm name (key prefix gs/<swarm>)")
    ap.add_argument("--rate-hz", type=_RATE, default=None,
                    help=f"control rate {CONTROL_RATE_HZ[0]:g}..{CONTROL_RATE_HZ[1]:g} Hz "
                         "(default: the scenario's)")
    ap.add_argument("--stale-ms", type=_STALE_MS, default=None,
                    help="neighbour samples older than this are not used (1..10000 and at "
                         f"least one control period; default {STALE_DEFAULT_MS:g}, or two "
                         "control periods when longer, i.e. below 40 Hz)")
    ap.add_argument("--beacon-hz", type=_BEACON, default=None,
                    help="rate of the range-filtered estimate beacon (est/<cell>/<id>) that "
                         "every agent within R receives; control neighbours get every tick on "
                         "ctl/<id> (1 Hz up to the control rate; default 20, at most the "
                         "control rate)")
    ap.add_argument("--on-exit", choices=("hold", "land"), default="hold")
    ap.add_argument("--leader-loss-s", type=_LEADER_LOSS_S, default=1.0,
                    help="fail safe when the leader's liveliness token has been gone this "
                         "long during the mission (default 1.0, as PX4's COM_OF_LOSS_T)")
    ap.add_argument("--leader-loss-action", choices=("hold", "land", "none"), default="hold",
                    help="what the leader-loss failsafe commands (default hold)")
    ap.add_argument("--no-ga", action="store_true", help="never exchange goals")
    ap.add_argument("--no-safety", action="store_true",
                    help="fly the paper's command unfiltered: no collision avoidance (for "
                         "comparisons; the scenario's [safety] enabled = false does the same)")
    ap.add_argument("--impair", type=_impair, default=None,
                    metavar="loss=P,delay_ms=D,jitter_ms=J,seed=S",
                    help="fault injection (tests): drop received estimate samples with "
                         "probability P, deliver the rest D +- J ms late, seeded "
                         "(agent/runtime/impair.py)")
    ap.add_argument("--log-level", default="INFO", type=str.upper,
                    choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    args = ap.parse_args(argv)
    logging.basicConfig(level=args.log_level,
                        format=f"%(asctime)s agent{args.id} %(levelname)s %(message)s")
    sc = load_scenario(args.scenario)
    if not 1 <= args.id <= sc.n_agents:
        ap.error(f"--id {args.id}: expected 1..{sc.n_agents} for scenario {sc.name}")
    _secure(ap, args)
    rate_hz = args.rate_hz or sc.control.rate_hz
    if args.beacon_hz is None:
        args.beacon_hz = min(BEACON_DEFAULT_HZ, rate_hz)
    elif args.beacon_hz > rate_hz:
        ap.error(f"--beacon-hz {args.beacon_hz:g}: expected at most the control rate, "
                 f"{rate_hz:g} Hz (the beacon goes out on control ticks)")
    period_ms = 1000.0 / rate_hz
    if args.stale_ms is None:
        args.stale_ms = max(STALE_DEFAULT_MS, 2.0 * period_ms)
    elif args.stale_ms < period_ms:
        # a neighbour's newest sample is up to one of its periods old: a shorter limit
        # would drop most of them and the estimator would run without its neighbours
        ap.error(f"--stale-ms {args.stale_ms:g}: expected at least one control period, "
                 f"{period_ms:g} ms at {rate_hz:g} Hz")
    if args.mavlink_key is not None:
        try:
            args.mavlink_key = load_key(args.mavlink_key, "--mavlink-key")
        except SigningKeyError as exc:
            ap.error(str(exc))
    args.zenoh = args.zenoh or [DEFAULT_ROUTER]
    args.mavlink = args.mavlink or f"udpin:127.0.0.1:{14540 + args.id - 1}"
    try:  # before any session or socket is opened
        parse_url(args.mavlink)
    except VehicleLinkError as exc:
        ap.error(f"--mavlink: {exc}")
    return sc, args
