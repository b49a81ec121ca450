"""The console script's error contract: input errors are one line and exit 2, bugs keep
their traceback (an IllegalTransition of any state machine is a bug)."""

from __future__ import annotations

import types

import pytest

from agent.core.swap_protocol import IllegalTransition as ProtocolBug
from agent.offboard import IllegalTransition as OffboardBug
from ground import cli
from gscommon.errors import GoalswapError
from sim_plant.errors import IllegalTransition as PlantBug


def _fake_command(monkeypatch: pytest.MonkeyPatch, exc: BaseException) -> None:
    def main(argv: list[str]) -> int:
        raise exc

    monkeypatch.setattr(cli.importlib, "import_module",
                        lambda name: types.SimpleNamespace(main=main))


def test_an_input_error_is_one_line_and_exit_2(monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    _fake_command(monkeypatch, GoalswapError("scenario x.toml: [goals] missing"))
    assert cli.main(["sim", "x.toml"]) == 2
    assert capsys.readouterr().err == "goalswap sim: error: scenario x.toml: [goals] missing\n"


@pytest.mark.parametrize("bug", [ProtocolBug("agent 1: idle -> await_ack"),
                                 OffboardBug("offboard: armed -> wait_heartbeat"),
                                 PlantBug("mode", "OFFBOARD", "arm")])
def test_a_state_machine_bug_keeps_its_traceback(monkeypatch: pytest.MonkeyPatch,
                                                 bug: Exception) -> None:
    _fake_command(monkeypatch, bug)
    with pytest.raises(type(bug)):
        cli.main(["sim", "x.toml"])


@pytest.mark.parametrize("code, rc, err", [(2, 2, ""), (0, 0, ""), (None, 0, ""),
                                           ("bad thing", 1, "bad thing\n")])
def test_an_argparse_exit_becomes_the_return_code(monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture[str],
                                                  code: int | str | None, rc: int,
                                                  err: str) -> None:
    """argparse exits 2 on a bad option (after its one line) and 0 on --help: ``main``
    returns that code, so callers and tests see the same status as the shell."""
    _fake_command(monkeypatch, SystemExit(code))
    assert cli.main(["agent", "x.toml"]) == rc
    assert capsys.readouterr().err == err


def test_a_real_bad_option_returns_2_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["sim", "scenarios/pentagon.toml", "--control-rate", "inf"]) == 2
    err = capsys.readouterr().err
    assert err == ("goalswap sim: error: argument --control-rate: expected a rate in "
                   "[1, 10000] Hz, found 'inf' (see goalswap sim --help)\n")
