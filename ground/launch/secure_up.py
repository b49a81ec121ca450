"""``goalswap up``'s security (secure by default): the profile a run flies with — a new
throwaway one in ``RUN_DIR/secure`` unless ``--secure DIR`` names one, none with
``--insecure`` — its checks against the plan, and what another terminal needs to join."""

from __future__ import annotations

import argparse

from ground.launch.plan import Plan, UpError
from ground.secure.init import init_profile
from gscommon.errors import GoalswapError
from gscommon.secure import MONITOR, RoleCreds, follower_role, load_profile
from sim_plant.ports import PortConfig

__all__ = ["another_terminal", "make_run_profile", "prepare_security", "watch_creds"]


def prepare_security(args: argparse.Namespace) -> None:
    """Before the plan: a given profile's swarm is the run's swarm (``--swarm`` must agree)."""
    if args.secure is None:
        return
    p = load_profile(args.secure)
    if args.swarm is not None and args.swarm != p.swarm:
        raise UpError(f"--swarm {args.swarm} but the profile {args.secure} is for swarm "
                      f"{p.swarm!r} (its access rules name gs/{p.swarm}/...)")
    args.swarm = p.swarm


def make_run_profile(plan: Plan, args: argparse.Namespace) -> None:
    """Create the run's throwaway profile (default), or check that ``--secure DIR`` has a
    follower role and a vehicle key for every follower of the scenario."""
    if plan.secure_dir is None:
        return
    n = plan.sc.n_agents
    if args.secure is None:
        wildcard = plan.listen_host in ("0.0.0.0", "::", "127.0.0.1")
        init_profile(plan.secure_dir, list(range(1, n + 1)), swarm=plan.swarm,
                     router_hosts=[] if wildcard else [plan.listen_host])
        return
    p = load_profile(plan.secure_dir)
    missing = [i for i in range(1, n + 1)
               if follower_role(i) not in p.roles or i not in p.vehicles]
    if missing:
        raise UpError(f"--secure {plan.secure_dir}: no credentials for followers {missing} of "
                      f"{plan.sc.name} (make the profile with --scenario {plan.scenario_path})")
    try:
        for role in ("router", "leader", "plant", MONITOR, "recorder"):
            p.role(role)
    except GoalswapError as exc:
        raise UpError(f"--secure {plan.secure_dir}: {exc}") from None


def watch_creds(plan: Plan) -> RoleCreds | None:
    """The credentials of up's own session: it only watches (the monitor role)."""
    if plan.secure_dir is None:
        return None
    return load_profile(plan.secure_dir).role(MONITOR)


def another_terminal(plan: Plan) -> list[str]:
    """How another terminal's monitor and command join this swarm (no secret in them: the
    profile directory is named, its files stay where they are)."""
    sec = f" --secure {plan.secure_dir}" if plan.secure_dir is not None else ""
    common = f"--zenoh {plan.endpoint} --swarm {plan.swarm}{sec}"
    lines = [f"from another terminal: goalswap monitor {common} --scenario "
             f"{plan.scenario_path}; goalswap command hold|resume|land|rtl {common}"]
    if plan.secure_dir is not None and plan.gcs:
        gcs = PortConfig().gcs_remote + plan.udp_offset
        lines.append(f"GCS links (udp 127.0.0.1:{gcs}) are MAVLink-signed: a ground station "
                     f"needs vehicle i's key {plan.secure_dir}/mavlink/vehicle-<i>.key "
                     "(MAVProxy `signing key`, QGroundControl's MAVLink signing), else it "
                     "sees the vehicles but none of their state; or run up --insecure")
    if plan.secure_dir is None:
        lines.append(f"INSECURE (--insecure): anyone who reaches {plan.listen_endpoint} can "
                     "command this swarm")
    return lines
