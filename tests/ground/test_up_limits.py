"""``goalswap up`` refuses what the plant or the port space cannot hold before it starts
anything (ground/launch/plan.py): the plant's vehicle limit, taken from
``sim_plant.ports.check_port_layout``, and every derived port inside 1..65535."""

from __future__ import annotations

from pathlib import Path

import pytest

from ground.launch import up
from ground.launch.plan import (
    Plan,
    UpError,
    check_port_range,
    check_vehicle_limit,
    make_plan,
)
from ground.launch.secure_up import another_terminal
from ground.scenario_gen import generate
from gscommon.errors import GoalswapError
from gscommon.scenario import load_scenario, parse_scenario
from sim_plant.ports import PortConfig, check_port_layout, max_vehicles


def _grid(n: int) -> str:
    return generate("grid", n, 2)


def test_max_vehicles_is_the_largest_layout_the_plant_accepts():
    for gcs in (False, True):
        n = max_vehicles(PortConfig(), gcs)
        check_port_layout(PortConfig(), tuple(range(1, n + 1)), gcs)  # accepted
        with pytest.raises(GoalswapError):
            check_port_layout(PortConfig(), tuple(range(1, n + 2)), gcs)
    assert max_vehicles(PortConfig(), False) == 40  # PX4's 14540+i / 14580+i (docs/plant.md)
    assert max_vehicles(PortConfig().shifted(20000), True) == 40  # whatever the offset
    moved = PortConfig(offboard_remote=20540)  # the plant's advice for more vehicles
    assert max_vehicles(moved, False, limit=500) == 500


def test_a_swarm_the_plant_would_refuse_is_refused_in_one_line():
    check_vehicle_limit(parse_scenario(_grid(40), "forty.toml"), gcs=True)  # fits
    with pytest.raises(UpError) as info:
        check_vehicle_limit(parse_scenario(_grid(200), "big.toml"), gcs=False)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("big.toml: 200 followers, but one plant on PX4 SITL's ports hosts "
                          "at most 40")


def test_make_plan_refuses_200_followers_before_probing_ports_or_making_the_run_dir(
        tmp_path: Path):
    path = tmp_path / "big.toml"
    path.write_text(_grid(200))
    run_dir = tmp_path / "run"
    args = up._parser().parse_args([str(path), "--out", str(run_dir)])
    with pytest.raises(UpError, match="200 followers"):
        make_plan(args)
    assert not run_dir.exists()


def _plan(offset: int, gcs: bool, router_port: int = 7447) -> Plan:
    sc = load_scenario("scenarios/pentagon.toml")
    return Plan("scenarios/pentagon.toml", sc, Path("runs/x"), "default", router_port, offset,
                gcs, False, True, "hold", 10.0)


def test_every_derived_port_must_be_a_port():
    check_port_range(_plan(0, gcs=True))
    assert 14550 in _plan(0, gcs=True).derived_ports()  # the GCS remote port counts too
    assert max(_plan(0, gcs=False).derived_ports()) == 14584
    with pytest.raises(UpError, match=r"leave 1\.\.65535 \(e\.g\. 65574\)"):
        check_port_range(_plan(47000, gcs=True))  # 18570 + 47000 + 4
    check_port_range(_plan(47000, gcs=False))  # without GCS links the top is 14584 + 47000


def test_compose_refuses_a_shared_plant_it_could_not_start(tmp_path: Path, capsys):
    from ground.cli import main as goalswap

    path = tmp_path / "big.toml"
    path.write_text(_grid(200))
    assert goalswap(["compose", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "200 followers, but one shared plant hosts at most 40" in err
    assert "--plant per-vehicle" in err
    assert goalswap(["compose", str(path), "--plant", "per-vehicle"]) == 0  # one each
    assert capsys.readouterr().out.count("plant-") >= 200


def test_up_says_how_the_field_runs_the_auction_policys_mission_start_auction(capsys):
    """A new user flying an auction scenario is told before the start that the mission clock
    waits for the followers' auction; paper scenarios and --no-ga runs get no such line."""
    grid = parse_scenario(_grid(9), "grid9.toml")  # generated: the default policy, auction
    assert grid.assignment.policy == "auction"
    plan = Plan("grid9.toml", grid, Path("runs/x"), "default", 7447, 0, True, False, True,
                "hold", 10.0)
    up._announce(plan, up._parser().parse_args(["grid9.toml"]))
    err = capsys.readouterr().err
    assert "goalswap up: policy auction: the followers run its mission-start auction" in err
    assert "the mission clock starts once they all agree on its result" in err
    assert _plan(0, gcs=True).policy_note() is None  # pentagon: policy paper
    assert "--no-auction" not in plan.commands()["leader"]
    plan.no_ga = True
    assert plan.policy_note() is None
    assert "--no-auction" in plan.commands()["leader"]  # its followers run no auction


def test_up_warns_of_control_edges_that_start_beyond_comm_range(capsys):
    """A hand-written comm_range_m = 0.01: up names the key and the edges before it starts
    (the generator's warning), and says nothing of the kind for the shipped pentagon."""
    text = Path("scenarios/pentagon.toml").read_text().replace("comm_range_m = 2.0",
                                                                "comm_range_m = 0.01")
    sc = parse_scenario(text, "short.toml")
    plan = Plan("short.toml", sc, Path("runs/x"), "default", 7447, 0, True, False, True,
                "hold", 10.0)
    up._announce(plan, up._parser().parse_args(["short.toml"]))
    err = capsys.readouterr().err
    assert ("goalswap up: WARNING 5 of 5 control edges start longer than comm_range_m = 0.01 "
            "([assignment], seed 1): 1-2 (") in err
    up._announce(_plan(0, gcs=True), up._parser().parse_args(["scenarios/pentagon.toml"]))
    assert "comm_range_m" not in capsys.readouterr().err


def test_up_says_the_gcs_link_is_signed_and_how_to_connect():
    """newuser pass 2, section 8: a GCS on 14550 under the default secure up saw disarmed
    vehicles with NaN positions, and nothing said the link was signed."""
    plan = _plan(3, gcs=True)
    plan.secure_dir = Path("runs/x/secure")
    lines = another_terminal(plan)
    gcs = [ln for ln in lines if ln.startswith("GCS links")]
    assert len(gcs) == 1 and "udp 127.0.0.1:14553" in gcs[0]
    assert "runs/x/secure/mavlink/vehicle-<i>.key" in gcs[0] and "--insecure" in gcs[0]
    assert "hold|resume|land|rtl" in lines[0]
    plan.gcs = False  # --no-gcs: no GCS link, nothing to say
    assert not any(ln.startswith("GCS links") for ln in another_terminal(plan))
    plan.gcs, plan.secure_dir = True, None  # --insecure: unsigned, the INSECURE line says so
    assert not any(ln.startswith("GCS links") for ln in another_terminal(plan))
