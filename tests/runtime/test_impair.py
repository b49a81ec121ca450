"""agent/runtime/impair.py: the fault campaign's seeded loss, delay and jitter of received
estimates, and the ``--impair`` option that turns it on (validated, one-line errors)."""

from __future__ import annotations

import statistics
from collections import Counter
from types import SimpleNamespace

import pytest

from agent.runtime.agent_args import parse_agent_args
from agent.runtime.impair import EstimateImpairment, ImpairError, ImpairSpec, parse_impair
from agent.runtime.inbox import Inbox
from tests.conftest import SCENARIOS
from tests.runtime.test_inbox import _est, _io, _Ring


def test_spec_parses_any_subset_in_any_order():
    assert parse_impair("seed=7,loss=0.3,jitter_ms=10,delay_ms=20") == ImpairSpec(0.3, 20, 10, 7)
    assert parse_impair("loss=0.5") == ImpairSpec(loss=0.5)
    assert str(ImpairSpec(0.1, 5, 0, 3)) == "loss=0.1,delay_ms=5,jitter_ms=0,seed=3"


@pytest.mark.parametrize(("text", "says"), [
    ("loss=1", "loss: expected a probability 0 <= loss < 1, found 1"),
    ("loss=-0.1", "loss: expected a probability"),
    ("loss=nan", "loss: expected a finite number"),
    ("delay_ms=-5", "delay_ms: expected 0..10000 ms, found -5"),
    ("jitter_ms=1e9", "jitter_ms: expected 0..10000 ms"),
    ("seed=1.5", "seed: expected an integer >= 0, found 1.5"),
    ("drop=0.3", "name one of loss, delay_ms, jitter_ms, seed, found 'drop=0.3'"),
    ("loss", "expected name=value"),
    ("loss=0.1,loss=0.2", "loss given twice"),
    ("delay_ms=abc", "delay_ms: expected a number, found 'abc'"),
])
def test_bad_specs_name_the_field(text: str, says: str):
    with pytest.raises(ImpairError, match=None) as exc:
        parse_impair(text)
    assert says in str(exc.value)


def test_the_agent_option_rejects_a_bad_spec_in_one_line(capsys: pytest.CaptureFixture[str]):
    with pytest.raises(SystemExit) as exc:
        parse_agent_args([str(SCENARIOS / "pentagon.toml"), "--id", "1", "--impair", "loss=2"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["goalswap agent: error: argument --impair: loss: expected a probability "
                   "0 <= loss < 1, found 2 (see goalswap agent --help)"]
    _, args = parse_agent_args([str(SCENARIOS / "pentagon.toml"), "--id", "1", "--impair",
                                "loss=0.3,seed=7"])
    assert args.impair == ImpairSpec(loss=0.3, seed=7)


def test_loss_drops_about_the_given_fraction_and_the_same_samples_for_a_seed():
    def kept(seed: int) -> list[int]:
        imp: EstimateImpairment[int] = EstimateImpairment(ImpairSpec(loss=0.3, seed=seed))
        out = []
        for i in range(10_000):
            imp.admit(i, i * 10_000)
            out += list(imp.due(i * 10_000))
        assert imp.lost + len(out) == 10_000
        return out

    a = kept(7)
    assert abs(len(a) / 10_000 - 0.7) < 0.02
    assert a == sorted(a)  # no delay: arrival order
    assert a == kept(7) and a != kept(8)


def test_delay_holds_each_sample_until_its_due_time():
    imp: EstimateImpairment[str] = EstimateImpairment(ImpairSpec(delay_ms=20))
    imp.admit("a", 1_000)
    imp.admit("b", 5_000)
    assert list(imp.due(20_999)) == [] and imp.held == 2
    assert list(imp.due(21_000)) == ["a"]
    assert list(imp.due(24_999)) == []
    assert list(imp.due(25_000)) == ["b"] and imp.held == 0


def test_jitter_spreads_the_delay_and_reorders_close_samples():
    imp: EstimateImpairment[int] = EstimateImpairment(ImpairSpec(delay_ms=20, jitter_ms=10,
                                                                 seed=3))
    delays: list[float] = []
    for i in range(2_000):
        imp.admit(i, i * 1_000)  # 1 ms apart: jitter of +-10 ms must reorder some
    out: list[int] = []
    for t in range(0, 2_100_000, 500):
        for i in imp.due(t):
            out.append(i)
            delays.append((t - i * 1_000) / 1000)
    assert sorted(out) == list(range(2_000))
    assert out != sorted(out)
    assert 10.0 <= min(delays) and max(delays) <= 30.5
    assert abs(statistics.mean(delays) - 20.0) < 1.0


def test_the_inbox_impairs_estimates_before_decoding_them():
    c: Counter[str] = Counter()
    io = _io(cells=SimpleNamespace(subs={}),
             ctl_subs={2: _Ring(*[("gs/t/ctl/2", _est(2, t)) for t in range(1, 201)])})
    inbox = Inbox(io, 1, c, impair=ImpairSpec(loss=0.5, delay_ms=10, seed=1))  # type: ignore[arg-type]
    assert list(inbox.estimates(1_000, {}, 10)) == []  # all held (or lost)
    late = [e.t_us for e in inbox.estimates(11_000, {}, 10)]
    assert 70 < len(late) < 130 and late == sorted(late)
    assert c["impair_lost"] == 200 - len(late)


def test_up_passes_agent_args_to_every_follower(tmp_path):
    from ground.launch.plan import make_plan
    from ground.launch.up import _parser

    args = _parser().parse_args([str(SCENARIOS / "pentagon.toml"), "--out", str(tmp_path),
                                 "--port-offset", "30000", "--no-gcs",
                                 "--agent-arg=--impair=loss=0.3,seed=7", "--no-safety"])
    cmds = make_plan(args).commands()
    for i in range(1, 6):
        assert cmds[f"agent{i}"][-2:] == ["--no-safety", "--impair=loss=0.3,seed=7"]
    assert not any("--impair" in a for a in cmds["leader"] + cmds["plant"])
