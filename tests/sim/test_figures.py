"""separation.png: the closest pair over time against min_separation_m, from the
simulator (``goalswap sim``) and from RunResults built by hand."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from ground.cli import main as goalswap
from ground.sim.engine import RunResult
from ground.sim.figures import separation_figure, write_figures

ROOT = Path(__file__).resolve().parents[2]
PNG = b"\x89PNG\r\n\x1a\n"


def _run(name: str, dip_m: float) -> RunResult:
    """A run whose closest pair dips from 1 m to ``dip_m`` at t = 1 s."""
    t = np.linspace(0.0, 2.0, 201)
    d = 1.0 - (1.0 - dip_m) * np.exp(-((t - 1.0) / 0.2) ** 2)
    res = RunResult(name=name, seed=1, t=t.tolist(), v=np.exp(-t).tolist(),
                    sum_delta_sq=np.exp(-t).tolist(), min_distance=d.tolist())
    res.min_separation_m, res.min_separation_t_s = float(d.min()), 1.0
    res.min_separation_pair = (2, 4)
    return res


def test_separation_lines_shading_and_closest_approach() -> None:
    runs = {"with_ga": _run("with_ga", 0.15), "without_ga": _run("without_ga", 0.6)}
    fig = separation_figure(runs, sep_m=0.4, contact_m=0.1)
    try:
        ax = fig.axes[0]
        levels = sorted(ln.get_ydata()[0] for ln in ax.lines
                        if len(ln.get_ydata()) == 2 and ln.get_ydata()[0] == ln.get_ydata()[1])
        assert levels == pytest.approx([0.1, 0.4])  # contact and min_separation lines
        shaded = ax.collections
        assert len(shaded) == 1  # only the run that went below 0.4 m is shaded
        ys = np.concatenate([p.vertices[:, 1] for p in shaded[0].get_paths()])
        assert ys.min() == pytest.approx(0.15, abs=1e-3) and ys.max() <= 0.4 + 1e-9
        texts = [tx.get_text() for tx in ax.texts]
        assert " 2-4 0.15 m" in texts and " 2-4 0.6 m" in texts
        assert ax.get_ylim()[0] == 0.0
    finally:
        plt.close(fig)


def test_written_only_with_a_series_and_the_line_from_the_safety_stats(tmp_path) -> None:
    goals = np.array([[1.0, 0.0], [0.0, 1.0]])
    bare = _run("with_ga", 0.3)
    bare.min_distance = []
    paths = write_figures({"with_ga": bare}, goals, 2, 1.0, tmp_path / "a")
    assert "separation.png" not in {p.name for p in paths}
    run = _run("with_ga", 0.3)
    run.safety = {"enabled": True, "separation_m": 0.4}
    paths = write_figures({"with_ga": run}, goals, 2, 1.0, tmp_path / "b")
    sep = tmp_path / "b" / "separation.png"
    assert sep in paths and sep.read_bytes()[:8] == PNG and sep.stat().st_size > 5000


def test_goalswap_sim_writes_separation_png(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(ROOT)
    out = tmp_path / "sim"
    assert goalswap(["sim", "scenarios/pentagon.toml", "--duration", "1.0", "--quiet",
                     "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert len(s["with_ga"]["series"]["min_distance"]) == len(s["with_ga"]["series"]["t"])
    data = (out / "separation.png").read_bytes()
    assert data[:8] == PNG and len(data) > 5000
