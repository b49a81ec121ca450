"""``goalswap attack``'s options and the pieces of the replay that need no swarm."""

from __future__ import annotations

import pytest

from ground.attacks.cli import main
from ground.attacks.replay import Report
from ground.attacks.rows import CASES, OBEYED, REJECTED, Outcome, select
from ground.attacks.target import AttackError, Target
from gscommon.keys import Keys
from gscommon.scenario import load_scenario
from tests.conftest import SCENARIOS


def test_an_unknown_case_is_named_with_the_known_ones() -> None:
    with pytest.raises(AttackError, match="unknown attack 'nope'; expected one of prepare_commit"):
        select(["nope"])
    assert [c.name for c in select(["land", "claim"])] == ["land", "claim"]
    assert [c.name for c in select(None)] == [c.name for c in CASES]


def test_the_cli_wants_an_endpoint_and_a_scenario_or_fly(capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    with pytest.raises(SystemExit) as e:
        main(["tcp/127.0.0.1:1"])
    assert e.value.code == 2
    assert "give ENDPOINT and --scenario" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["tcp/127.0.0.1:1", "--scenario", str(SCENARIOS / "pentagon.toml"),
              "--as", "follower-3"])
    assert "--as ROLE needs --secure DIR" in capsys.readouterr().err


def test_vehicle_ports_follow_px4_sitl_and_need_the_offset() -> None:
    sc = load_scenario(SCENARIOS / "pentagon.toml")
    t = Target("tcp/127.0.0.1:1", Keys("s"), sc, udp_offset=100, gcs=False)
    assert (t.offboard_port(2), t.agent_port(2)) == (14681, 14641)
    with pytest.raises(AttackError, match="no GCS links"):
        t.gcs_port(2)
    with pytest.raises(AttackError, match="offset is unknown"):
        Target("tcp/127.0.0.1:1", Keys("s"), sc).agent_port(1)
    with pytest.raises(AttackError, match="no secure profile"):
        t.creds("follower-1")


def test_the_report_is_a_table_a_user_can_paste() -> None:
    r = Report(True, [Outcome("cmd_hold", "anyone", REJECTED, "cannot connect", "a | b"),
                      Outcome("cmd_land", "follower-3", OBEYED, "", "acked")])
    lines = r.table().splitlines()
    assert lines[2] == "| cmd_hold | anyone | rejected | cannot connect | a / b |"
    assert lines[3] == "| cmd_land | follower-3 | obeyed |  | acked |"
    assert r.outcomes[1].line() == "cmd_land as follower-3: obeyed: acked"
