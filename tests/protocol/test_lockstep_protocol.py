"""The swap protocol inside the lockstep simulator (``goalswap sim --assignment protocol``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agent.core.swap_protocol import Phase
from ground.cli import main as goalswap
from ground.sim.cli import run_scenario
from ground.sim.engine import LockstepSim, SimConfig
from ground.sim.protocol_assigner import ProtocolAssigner

ROOT = Path(__file__).resolve().parents[2]


class Watched(ProtocolAssigner):
    """Checks after every control step: two agents share a slot only while the partner of a
    committed transaction has not learnt it yet, and never for longer than ``limit_s``."""

    limit_s = 0.0

    def step(self, t_s, instant, p, v, est):
        out = super().step(t_s, instant, p, v, est)
        slots = [ag.slot for ag in self.agents]
        dup = len(slots) != len(set(slots))
        if dup:
            for k in set(slots):
                holders = [i for i, s in enumerate(slots) if s == k]
                if len(holders) < 2:
                    continue
                assert len(holders) == 2, (t_s, slots)
                x, y = holders
                pair = [(a, b) for a, b in ((x, y), (y, x))
                        if self.agents[b].phase is Phase.PREPARED
                        and self.agents[b].lock is not None
                        and self.agents[b].lock.initiator == a
                        and self.agents[b].lock in self.committed]
                assert pair, f"t={t_s}: slot {k} held by {x} and {y} outside an in-doubt pair"
                since = self.committed[self.agents[pair[0][1]].lock]
                self.dup_max_s = max(getattr(self, "dup_max_s", 0.0), t_s - since)
        return out


def _run(pentagon, seed, delay_s, loss, duration=1.0, watched=True):
    cls = Watched if watched else ProtocolAssigner
    asg = cls(pentagon, "paper", 1e-3, delay_s, loss, seed=seed)
    cfg = SimConfig(assignment=True, seed=seed, duration_s=duration, control_dt_s=1e-3)
    return LockstepSim(pentagon, cfg, "with_ga", asg).run(), asg


@pytest.mark.parametrize("seed", [2, 3])
def test_zero_delay_protocol_reproduces_the_ideal_run(pentagon, seed):
    """With a perfect instantaneous link every transaction completes inside the step of its
    instant t_k, on the same broadcast data, with the same greedy: the swaps and V(t) are the
    ideal assigner's to rounding (measured: bit-identical)."""
    ideal = run_scenario(pentagon, ["with_ga"], "paper", seed, 1.0, 1e-3)["with_ga"]
    proto, asg = _run(pentagon, seed, 0.0, 0.0)
    assert len(ideal.swaps) >= 1
    assert [(s["t"], s["agents"]) for s in proto.swaps] == \
        [(s["t"], s["agents"]) for s in ideal.swaps]
    np.testing.assert_allclose(proto.v, ideal.v, rtol=0, atol=1e-9 * max(ideal.v))


def test_5ms_delay_keeps_the_swaps_and_the_integral_of_v_within_5_percent(pentagon):
    """Each swap lands one commit latency (2 message delays = 10 ms) after its t_k, so V(t)
    jumps later; the swaps are the same and the integral of V moves by a few percent
    (measured 0.5-3.5 % over seeds 1-4, 10 s)."""
    ideal = run_scenario(pentagon, ["with_ga"], "paper", 3, 1.0, 1e-3)["with_ga"]
    proto, asg = _run(pentagon, 3, 0.005, 0.0)
    assert [s["agents"] for s in proto.swaps] == [s["agents"] for s in ideal.swaps]
    for sp, si in zip(proto.swaps, ideal.swaps, strict=True):
        assert sp["t"] == pytest.approx(si["t"] + 0.010, abs=1.5e-3)
    assert proto.integral_v == pytest.approx(ideal.integral_v, rel=0.05)
    st = asg.stats()
    assert st["latency_commit_s"]["max"] == pytest.approx(0.010, abs=1.5e-3)
    assert st["latency_all_applied_s"]["max"] == pytest.approx(0.015, abs=1.5e-3)
    assert asg.dup_max_s <= 0.005 + 1.5e-3  # partner learns one delay after the commit


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_loss_20_percent_never_duplicates_a_slot_and_ends_in_a_permutation(pentagon, seed):
    proto, asg = _run(pentagon, seed, 0.005, 0.2, duration=2.0)
    assert len(proto.swaps) >= 1
    assert sorted(proto.final_slot_of) == list(range(5))
    assert asg.link.stats["dropped"] > 0
    assert all(ag.phase is Phase.IDLE for ag in asg.agents)
    assert getattr(asg, "dup_max_s", 0.0) < 0.2


def test_cli_compare_with_protocol(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    out = tmp_path / "cmp"
    rc = goalswap(["sim", "scenarios/pentagon.toml", "--duration", "1.0", "--quiet",
                   "--no-figures", "--compare", "--seed", "3", "--assignment", "protocol",
                   "--delay-ms", "5", "--loss", "0.1", "--out", str(out)])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["assignment"] == "protocol" and s["link"] == {"delay_ms": 5.0, "loss": 0.1}
    assert {"without_ga", "with_ga", "hungarian"} <= set(s)
    w = s["with_ga"]
    assert w["n_swaps"] >= 1 and sorted(w["final"]["slot_of_agent"]) == [1, 2, 3, 4, 5]
    assert w["protocol"]["committed"] == w["n_swaps"]
    assert {"t", "agents", "slots_before", "slots_after", "e_cur", "e_new"} <= set(w["swaps"][0])
    assert "protocol" not in s["without_ga"]


def test_cli_default_is_ideal_and_rejects_bad_link(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    rc = goalswap(["sim", "scenarios/pentagon.toml", "--duration", "0.2", "--quiet",
                   "--no-figures", "--out", str(tmp_path / "i")])
    assert rc == 0
    assert json.loads((tmp_path / "i" / "summary.json").read_text())["assignment"] == "ideal"
    for bad in (["--loss", "1.5"], ["--delay-ms", "-1"]):
        assert goalswap(["sim", "scenarios/pentagon.toml", "--quiet", *bad]) == 2
        assert "goalswap sim:" in capsys.readouterr().err
