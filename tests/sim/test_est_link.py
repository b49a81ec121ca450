"""The lockstep simulator's estimate link (ground/sim/est_link.py, ``goalswap sim --est-*``):
a zero link is the ordinary simulator, and delayed samples that made eq. (2) diverge with
unlimited propagation keep the estimate within centimetres with the propagation horizon."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import numpy.testing as npt
import pytest

from ground.cli import main as goalswap
from ground.sim.engine import LockstepSim, SimConfig
from ground.sim.est_link import EstLinkSpec

ROOT = Path(__file__).resolve().parents[2]


def _run(sc, duration_s, link):
    cfg = SimConfig(duration_s=duration_s, control_dt_s=0.01, at_rest=True, est_link=link)
    return LockstepSim(sc, cfg).run()


def test_a_zero_link_is_the_ordinary_simulator(pentagon):
    plain = _run(pentagon, 2.0, None)
    zero = _run(pentagon, 2.0, EstLinkSpec())
    npt.assert_allclose(zero.est_err, plain.est_err, rtol=1e-9, atol=1e-12)
    npt.assert_allclose(zero.integral_sum_delta_sq, plain.integral_sum_delta_sq, rtol=1e-9)
    assert [s["agents"] for s in zero.swaps] == [s["agents"] for s in plain.swaps]
    assert zero.est_link is not None and zero.est_link["stale_uses"] == 0


def test_samples_120_ms_old_diverged_before_and_converge_with_the_horizon(sphere14):
    """Example 2 with every neighbour sample 120 ms old (stale limit 250 ms): propagated by
    the whole age with the neighbours' own v_hat, u_hat (eq. (2) before issue 12's fix) the
    estimates oscillate apart (19 m after 6 s); with the horizon they stay within 10 cm."""
    old = _run(sphere14, 6.0, EstLinkSpec(delay_s=0.12, stale_s=0.25, horizon_s=math.inf))
    new = _run(sphere14, 6.0, EstLinkSpec(delay_s=0.12, stale_s=0.25))
    assert old.est_err[-1] > 5.0 and old.est_err[-1] > old.est_err[300], old.est_err[-1]
    assert max(new.est_err[100:]) < 0.1, max(new.est_err[100:])


def test_a_jittered_lossy_link_keeps_example_2_s_estimate_within_15_cm(sphere14):
    """40 +- 30 ms and 20 % loss, the field's 50 ms staleness limit: neighbours drop in and
    out every tick (degree changes), the estimate stays within 15 cm of the leader (7 cm
    without any delay: the leader's jerk)."""
    res = _run(sphere14, 6.0, EstLinkSpec(delay_s=0.04, jitter_s=0.03, loss=0.2, seed=3))
    assert res.est_link is not None and res.est_link["lost"] > 0
    assert res.est_link["stale_uses"] > 1000
    assert max(res.est_err[100:]) < 0.15, max(res.est_err[100:])


def test_the_link_is_seeded(pentagon):
    spec = EstLinkSpec(delay_s=0.02, jitter_s=0.02, loss=0.3, seed=5)
    a, b = _run(pentagon, 1.0, spec), _run(pentagon, 1.0, spec)
    assert a.est_err == b.est_err and a.est_link == b.est_link
    c = _run(pentagon, 1.0, EstLinkSpec(delay_s=0.02, jitter_s=0.02, loss=0.3, seed=6))
    assert c.est_err != a.est_err


@pytest.mark.parametrize("bad", [{"loss": 1.0}, {"delay_s": -0.01}, {"stale_s": 0.0},
                                 {"horizon_s": -1.0}])
def test_a_bad_link_names_what_is_wrong(bad):
    with pytest.raises(ValueError, match="estimate link"):
        EstLinkSpec(**bad)


def test_goalswap_sim_est_options(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    out = tmp_path / "s"
    rc = goalswap(["sim", "scenarios/pentagon.toml", "--duration", "1.0", "--quiet",
                   "--no-figures", "--control-rate", "100", "--out", str(out),
                   "--est-delay-ms", "30", "--est-jitter-ms", "10", "--est-loss", "0.1",
                   "--est-horizon-ms", "inf", "--est-seed", "4"])
    assert rc == 0
    link = json.loads((out / "summary.json").read_text())["with_ga"]["est_link"]
    assert link["delay_ms"] == pytest.approx(30.0) and link["horizon_ms"] is None
    assert link["seed"] == 4 and link["lost"] > 0 and np.isfinite(link["stale_uses"])
    rc = goalswap(["sim", "scenarios/pentagon.toml", "--duration", "1.0", "--quiet",
                   "--no-figures", "--out", str(tmp_path / "t"), "--est-horizon-ms", "soon"])
    assert rc != 0 and "--est-horizon-ms" in capsys.readouterr().err
