"""``goalswap agent``'s command line (agent/runtime/agent_args.py): the beacon and the
staleness limit follow the control rate, and combinations that could not work are refused
in one line before anything is opened."""

from __future__ import annotations

import pytest

from agent.runtime.agent_args import parse_agent_args

S = "scenarios/pentagon.toml"  # control rate 100 Hz


def test_defaults_at_the_scenario_rate():
    sc, args = parse_agent_args([S, "--id", "2"])
    assert sc.control.rate_hz == 100.0 and args.rate_hz is None
    assert args.beacon_hz == 20.0 and args.stale_ms == 50.0
    assert args.swarm == "default" and args.mavlink == "udpin:127.0.0.1:14541"


def test_slow_control_rates_get_a_beacon_and_staleness_that_fit():
    _, args = parse_agent_args([S, "--id", "1", "--rate-hz", "10"])
    assert args.beacon_hz == 10.0  # at most one beacon per tick
    assert args.stale_ms == 200.0  # two 100 ms periods: a fresh sample is up to one old
    _, args = parse_agent_args([S, "--id", "1", "--rate-hz", "10", "--stale-ms", "100",
                                "--beacon-hz", "2.5"])
    assert (args.stale_ms, args.beacon_hz) == (100.0, 2.5)


@pytest.mark.parametrize("argv, line", [
    (["--beacon-hz", "500"], "--beacon-hz 500: expected at most the control rate, 100 Hz"),
    (["--beacon-hz", "0.5"], "argument --beacon-hz: expected a beacon rate in [1, 1000] Hz"),
    (["--rate-hz", "10", "--stale-ms", "50"],
     "--stale-ms 50: expected at least one control period, 100 ms at 10 Hz"),
    (["--stale-ms", "5"], "--stale-ms 5: expected at least one control period, 10 ms"),
    (["--id", "9"], "--id 9: expected 1..5 for scenario pentagon"),
    (["--rate-hz", "2000"], "argument --rate-hz: expected a control rate in [1, 1000] Hz"),
    (["--log-level", "chatty"], "argument --log-level: invalid choice: 'CHATTY'"),
    # the MAVLink URL, before any socket or session is opened
    (["--mavlink", "udpin:127.0.0.1:99999"],
     "--mavlink: MAVLink URL 'udpin:127.0.0.1:99999': port 99999 out of range (1-65535)"),
    (["--mavlink", "udpout:10.0.0.2:0"], "port 0 out of range (1-65535)"),
    (["--mavlink", "serial:/dev/ttyACM0:57600"],
     "serial links are not supported; bridge the flight controller's serial port to UDP "
     "with mavlink-router"),
    (["--mavlink", "/dev/ttyUSB0"], "serial links are not supported"),
    (["--mavlink", "udpin:127.0.0.1:x"], "expected a port number after the host"),
    (["--mavlink", "tcp:127.0.0.1:5760"], "expected udpin:HOST:PORT, udpout:HOST:PORT"),
])
def test_impossible_combinations_are_one_line_exit_2(capsys, argv, line):
    full = [S, *argv] if "--id" in argv else [S, "--id", "1", *argv]
    with pytest.raises(SystemExit) as exc:
        parse_agent_args(full)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("goalswap agent: error: ") and line in err


def test_mavlink_key_is_read_at_start_and_a_bad_file_is_one_line(tmp_path, capsys):
    _, args = parse_agent_args([S, "--id", "1"])
    assert args.mavlink_key is None  # unsigned, as before
    key = tmp_path / "vehicle-1.key"
    key.write_text("ab" * 32 + "\n")
    key.chmod(0o600)
    _, args = parse_agent_args([S, "--id", "1", "--mavlink-key", str(key)])
    assert args.mavlink_key == bytes.fromhex("ab" * 32)
    with pytest.raises(SystemExit) as exc:
        parse_agent_args([S, "--id", "1", "--mavlink-key", str(tmp_path / "nokey")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--mavlink-key" in err[0] and "nokey: cannot read" in err[0]
