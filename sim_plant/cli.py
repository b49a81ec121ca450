"""``goalswap plant`` / ``python -m sim_plant``: run the world process (thin entry point).

    python -m sim_plant SCENARIO [--vehicles 1,2,5-7] [--rate-hz 1000] [--host 127.0.0.1]
        [--port-offset N] [--offboard-port 14580] [--offboard-remote-port 14540]
        [--gcs-port 18570] [--gcs-remote-port 14550] [--no-gcs]
        [--signing-key FILE | --signing-key ID=FILE ...] [--hover-altitude-m 0]
        [--truth SWARM [--zenoh-connect tcp/127.0.0.1:7447] [--truth-rate-hz 20]]
        [--seed N] [--log-level info]

Errors the user can fix (bad scenario, port in use, bad option, unreadable key file) are
one line on stderr and exit code 2, without a traceback. SIGINT/SIGTERM stop cleanly (0).
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from collections.abc import Iterable
from types import FrameType

from gscommon.errors import GoalswapError
from gscommon.scenario import load_scenario
from gscommon.secure import PLANT, Profile, add_secure_argument, load_profile, secure_endpoints
from gscommon.validate import (
    HOVER_ALTITUDE_M,
    MAX_SEED,
    PHYSICS_RATE_HZ,
    OneLineParser,
    count,
    key_segment,
    number,
    port_number,
)
from sim_plant.commander import CommanderConfig
from sim_plant.errors import PlantConfigError
from sim_plant.server import PlantOptions, PlantServer, PortConfig, parse_vehicle_ids
from sim_plant.signing import load_signing_key

__all__ = ["build_parser", "main"]

_PHYSICS_RATE = number(*PHYSICS_RATE_HZ, unit="Hz", what="a physics rate")
_TRUTH_RATE = number(0.0, 1000.0, lo_open=True, unit="Hz", what="a rate")
_ALTITUDE = number(*HOVER_ALTITUDE_M, unit="m", what="an altitude")


def build_parser() -> argparse.ArgumentParser:
    d = PortConfig()
    ap = OneLineParser(
        prog="goalswap plant",
        description="Simulated vehicles speaking MAVLink 2 like PX4 SITL (one UDP port pair "
                    "per vehicle: offboard 14580+i -> 14540+i, GCS 18570+i -> 14550).")
    ap.add_argument("scenario", help="scenario TOML file")
    ap.add_argument("--vehicles", metavar="I,J,...",
                    help="host only these vehicle ids (1-based; default: all)")
    ap.add_argument("--rate-hz", type=_PHYSICS_RATE, default=None,
                    help=f"physics rate {PHYSICS_RATE_HZ[0]:g}..{PHYSICS_RATE_HZ[1]:g} Hz "
                         "(default: 1 / scenario plant.physics_dt_s)")
    ap.add_argument("--host", default=d.host, help=f"address to bind and send to ({d.host})")
    ap.add_argument("--port-offset", type=count(0, 65535, "a port offset"), default=0,
                    help="added to all four base ports (e.g. 10000 for a second world)")
    ap.add_argument("--offboard-port", type=port_number(), default=d.offboard_local,
                    help=f"offboard link local base port ({d.offboard_local})")
    ap.add_argument("--offboard-remote-port", type=port_number(), default=d.offboard_remote,
                    help=f"offboard link remote base port ({d.offboard_remote})")
    ap.add_argument("--gcs-port", type=port_number(), default=d.gcs_local,
                    help=f"GCS link local base port ({d.gcs_local})")
    ap.add_argument("--gcs-remote-port", type=port_number(), default=d.gcs_remote,
                    help=f"GCS remote port, shared by all vehicles ({d.gcs_remote})")
    ap.add_argument("--no-gcs", action="store_true", help="do not open the GCS links")
    ap.add_argument("--signing-key", action="append", default=[], metavar="[ID=]FILE",
                    help="enable MAVLink 2 signing with the key in FILE (for every vehicle, "
                         "or only vehicle ID); repeatable")
    ap.add_argument("--hover-altitude-m", type=_ALTITUDE, default=0.0,
                    help="fixed altitude of 2-D (planar) vehicles [m, z up] (0)")
    ap.add_argument("--truth", metavar="SWARM", type=key_segment, default=None,
                    help="also publish ground truth on zenoh under gs/SWARM/truth/<id> "
                         "(for the monitor; agents must not use it), the plant's contact "
                         "events and its statistics (gs/SWARM/plant/stats, ~1 Hz)")
    ap.add_argument("--zenoh-connect", action="append", default=None, metavar="ENDPOINT",
                    help="zenoh router endpoint for --truth (tcp/127.0.0.1:7447)")
    ap.add_argument("--truth-rate-hz", type=_TRUTH_RATE, default=20.0,
                    help="ground-truth publication rate, 0 < hz <= 1000 (20)")
    add_secure_argument(ap, PLANT)
    ap.add_argument("--seed", type=count(0, MAX_SEED, "a seed"), default=None,
                    help="seed for random initial positions (default: the scenario's)")
    ap.add_argument("--com-obl-rc-act", type=int, default=CommanderConfig.com_obl_rc_act,
                    metavar="N", help="PX4's COM_OBL_RC_ACT, the offboard-loss action: 3 "
                    "Return, 4 Land, 5 Hold, 7 Disarm; 0-2 (manual modes) need RC, so without "
                    "it NAV_RCL_ACT applies (default 5; PX4's own default is 0)")
    ap.add_argument("--nav-rcl-act", type=int, default=CommanderConfig.nav_rcl_act,
                    metavar="N", help="PX4's NAV_RCL_ACT, used when --com-obl-rc-act is 0-2: "
                    "1 Hold, 2 Return, 3 Land, 6 Disarm (default 2, as PX4)")
    ap.add_argument("--offboard-loss-latch", action="store_true",
                    help="not PX4: stay in the offboard-loss failsafe mode until a mode "
                    "request, instead of going back to OFFBOARD when setpoints resume")
    ap.add_argument("--log-level", default="info",
                    choices=["debug", "info", "warning", "error"])
    return ap


def _options(args: argparse.Namespace, vehicle_count_hint: int) -> PlantOptions:
    ports = PortConfig(args.host, args.offboard_port, args.offboard_remote_port,
                       args.gcs_port, args.gcs_remote_port).shifted(args.port_offset)
    for name, port in (("offboard-port", ports.offboard_local),
                       ("offboard-remote-port", ports.offboard_remote),
                       ("gcs-port", ports.gcs_local), ("gcs-remote-port", ports.gcs_remote)):
        if not 1 <= port <= 65535 - vehicle_count_hint:
            raise PlantConfigError(f"--{name}: port {port} out of range")
    keys: dict[int, bytes] = {}
    all_key: bytes | None = None
    for spec in args.signing_key:
        vid_text, sep, path = spec.partition("=")
        if sep and vid_text.strip().isdigit():
            keys[int(vid_text)] = load_signing_key(path)
        else:
            all_key = load_signing_key(spec)
    if all_key is not None:
        keys = {i: keys.get(i, all_key) for i in range(1, vehicle_count_hint + 1)}
    vids = parse_vehicle_ids(args.vehicles) if args.vehicles else None
    profile = load_profile(args.secure) if args.secure is not None else None
    truth_zenoh: tuple[tuple[str, str], ...] = ()
    if profile is not None:
        keys = _profile_keys(profile, vids or range(1, vehicle_count_hint + 1), keys)
        truth_zenoh = tuple(profile.role(PLANT).zenoh_inserts("client"))
        connect = tuple(secure_endpoints(args.zenoh_connect, "--zenoh-connect"))
    else:
        connect = tuple(args.zenoh_connect or ("tcp/127.0.0.1:7447",))
    try:
        commander = CommanderConfig(com_obl_rc_act=args.com_obl_rc_act,
                                    nav_rcl_act=args.nav_rcl_act,
                                    offboard_loss_latch=args.offboard_loss_latch)
    except ValueError as exc:
        raise PlantConfigError(f"--com-obl-rc-act / --nav-rcl-act: {exc}") from None
    # --rate-hz, --truth-rate-hz and --truth were checked by the parser (gscommon/validate.py)
    return PlantOptions(ports=ports, vehicle_ids=vids, physics_rate_hz=args.rate_hz,
                        hover_altitude_m=args.hover_altitude_m, signing_keys=keys,
                        gcs_link=not args.no_gcs, seed=args.seed, truth_swarm=args.truth,
                        truth_connect=connect, truth_rate_hz=args.truth_rate_hz,
                        truth_zenoh=truth_zenoh, commander=commander)


def _profile_keys(profile: Profile, vids: Iterable[int], given: dict[int, bytes]
                  ) -> dict[int, bytes]:
    """``--secure``: every hosted vehicle's signing key from the profile (a ``--signing-key``
    given for a vehicle wins)."""
    out = dict(given)
    for vid in vids:
        if vid not in out:
            out[vid] = load_signing_key(profile.mavlink_key_path(vid))
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level.upper()),
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        scenario = load_scenario(args.scenario)
        server = PlantServer(scenario, _options(args, scenario.n_agents))
    except GoalswapError as exc:
        print(f"goalswap plant: error: {exc}", file=sys.stderr)
        return 2

    def _on_signal(signum: int, _frame: FrameType | None) -> None:
        server.request_stop()

    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        print(f"goalswap plant: {len(server.vehicle_ids)} vehicle(s) of {scenario.name!r} "
              f"up; offboard udp {server.options.ports.host}:"
              f"{server.options.ports.offboard_local}+i; Ctrl-C stops", file=sys.stderr,
              flush=True)
        server.run()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        server.close()
    for vid in server.vehicle_ids:
        c = server.counters[vid]
        dropped = {k: v for k, v in sorted(c.items())
                   if k.startswith(("rx_bad", "rx_trunc", "rx_unknown", "rx_wrong",
                                    "rx_unsigned", "rx_replay", "setpoint_rej",
                                    "setpoint_non", "rx_handler"))}
        if dropped:
            logging.getLogger("sim_plant").info("vehicle %d dropped input: %s", vid, dropped)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
