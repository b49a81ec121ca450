"""The paper's figures from simulation (or field) results, as PNG files.

* ``swaps.png`` — formation snapshots at the exchange instants (Figs. 5 / 9): followers (blue
  circles), goals p0 + p*_i (orange squares), red arrows follower -> assigned goal, blue
  dashed control-graph edges, the exchanged pair highlighted; tau^- and tau side by side.
* ``formation.png`` — the formation at the snapshot time without vs with assignment
  (Figs. 6 / 10; xy and xz views in 3-D), the target shape dotted.
* ``lyapunov.png`` — V(t) without vs with assignment (and the Hungarian baseline) (Figs. 7 / 11).
* ``formation_error.png`` — sum |delta_i|^2 over time, same runs.
* ``separation.png`` — the closest pairwise distance over time per run (the runs'
  ``min_distance``), a dashed line at the scenario's ``min_separation_m`` with the time
  below it shaded, a dotted line at the contact distance 2 x ``vehicle_radius_m``, and each
  run's closest approach marked with its pair.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ground.sim.engine import RunResult, Snapshot  # noqa: E402

__all__ = ["separation_figure", "write_figures"]

_COLORS = {"without_ga": "tab:blue", "with_ga": "tab:orange", "hungarian": "tab:green",
           "protocol": "tab:red", "field": "black", "sim_protocol": "tab:red",
           "with_ga_no_safety": "tab:purple"}
_SPARE = ["tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray"]
_HL = ["tab:red", "tab:purple", "tab:green", "tab:brown", "tab:pink", "tab:olive"]


def _draw_formation(ax: plt.Axes, snap: Snapshot, goals: np.ndarray, axes: tuple[int, int],
                    title: str) -> None:
    i, j = axes
    pos = snap.positions
    goal_pos = snap.leader[None, :] + goals[snap.slot_of]
    # target shape: goals by slot order around the leader
    shape = snap.leader[None, :] + goals
    ax.plot(*shape[:, [i, j]].T, "k.", ms=2, alpha=0.4)
    for a, b in snap.edges:
        ax.plot(pos[[a, b], i], pos[[a, b], j], "b--", lw=0.8, alpha=0.7)
    ax.scatter(goal_pos[:, i], goal_pos[:, j], marker="s", s=36, facecolor="none",
               edgecolor="tab:orange", zorder=3)
    ax.scatter(pos[:, i], pos[:, j], marker="o", s=30, color="tab:blue", zorder=4)
    for k, (p, g) in enumerate(zip(pos, goal_pos, strict=True)):
        ax.annotate("", xy=(g[i], g[j]), xytext=(p[i], p[j]),
                    arrowprops={"arrowstyle": "->", "color": "red", "lw": 0.8, "alpha": 0.8})
        ax.text(p[i], p[j], f" {k + 1}", fontsize=7, color="navy")
    for c, k in enumerate(snap.highlight):
        col = _HL[c % len(_HL)]
        ax.scatter([pos[k, i]], [pos[k, j]], s=60, color=col, zorder=5)
        ax.scatter([goal_pos[k, i]], [goal_pos[k, j]], marker="s", s=60, color=col, zorder=5,
                   alpha=0.7)
    ax.plot([snap.leader[i]], [snap.leader[j]], "k*", ms=9)
    names = "xyz"
    ax.set_xlabel(f"{names[i]} [m]")
    ax.set_ylabel(f"{names[j]} [m]")
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)


def _swap_figure(run: RunResult, goals: np.ndarray, path: Path, max_swaps: int = 4) -> None:
    pairs = [(run.snapshots[k], run.snapshots[k + 1])
             for k in range(len(run.snapshots) - 1)
             if run.snapshots[k].label == "before" and run.snapshots[k + 1].label == "after"]
    pairs = pairs[:max_swaps]
    if not pairs:
        fig, ax = plt.subplots(figsize=(5, 2))
        ax.text(0.5, 0.5, "no exchange occurred", ha="center", va="center")
        ax.axis("off")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return
    fig, axs = plt.subplots(len(pairs), 2, figsize=(9, 4.2 * len(pairs)), squeeze=False)
    for row, (bef, aft) in enumerate(pairs):
        who = ", ".join(str(k + 1) for k in bef.highlight)
        _draw_formation(axs[row, 0], bef, goals, (0, 1),
                        f"t = tau^- = {bef.t_s:.2f} s (agents {who})")
        _draw_formation(axs[row, 1], aft, goals, (0, 1), f"t = tau = {aft.t_s:.2f} s")
    fig.suptitle("Followers' positions and assigned goals at the exchanging instants")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _formation_figure(runs: dict[str, RunResult], goals: np.ndarray, dim: int, t_s: float,
                      path: Path) -> None:
    known = ("without_ga", "with_ga", "hungarian")
    names = [n for n in known if n in runs] + [n for n in runs if n not in known]
    views = [(0, 1)] if dim == 2 else [(0, 1), (0, 2)]
    fig, axs = plt.subplots(len(views), len(names), figsize=(4.6 * len(names), 4.2 * len(views)),
                            squeeze=False)
    for c, name in enumerate(names):
        snaps = [s for s in runs[name].snapshots if s.label == "snapshot"]
        if not snaps:
            continue
        snap = snaps[0]
        for r, view in enumerate(views):
            lbl = "xy" if view == (0, 1) else "xz"
            _draw_formation(axs[r, c], snap, goals, view,
                            f"{name.replace('_', ' ')} — t = {snap.t_s:g} s ({lbl})")
    fig.suptitle(f"Followers' positions and assigned goals at t = {t_s:g} s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _series_figure(runs: dict[str, RunResult], attr: str, ylabel: str, title: str,
                   path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for name, run in runs.items():
        y = np.asarray(getattr(run, attr))
        ax.semilogy(run.t, np.maximum(y, 1e-12), label=name.replace("_", " "),
                    color=_COLORS.get(name))
        for sw in run.swaps if name != "without_ga" else []:
            ax.axvline(sw["t"], color=_COLORS.get(name), lw=0.4, alpha=0.4)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def separation_figure(runs: dict[str, RunResult], sep_m: float | None,
                      contact_m: float | None) -> plt.Figure:
    """The separation figure (not saved): one line per run with a ``min_distance`` series,
    shaded where below ``sep_m``, reference lines at ``sep_m`` and ``contact_m``."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    top = 0.0
    for name, run in runs.items():
        t = np.asarray(run.t, dtype=float)
        d = np.asarray(run.min_distance, dtype=float)
        if len(d) != len(t) or not len(d):
            continue
        d = np.where(d >= 0, d, np.nan)  # -1: fewer than two agents
        if not np.isfinite(d).any():
            continue
        col = _COLORS.get(name) or _SPARE[len(ax.lines) % len(_SPARE)]
        (line,) = ax.plot(t, d, label=name.replace("_", " "), color=col, lw=1.0)
        top = max(top, float(np.nanmax(d)))
        if sep_m is not None:
            below = d < sep_m
            if below.any():
                ax.fill_between(t, d, sep_m, where=below, color=line.get_color(), alpha=0.25,
                                lw=0, interpolate=True)
        k = int(np.nanargmin(d))
        ax.plot([t[k]], [d[k]], "v", color=line.get_color(), ms=6)
        pair = run.min_separation_pair
        lbl = f" {pair[0]}-{pair[1]} {d[k]:.3g} m" if pair != (0, 0) else f" {d[k]:.3g} m"
        ax.annotate(lbl, (t[k], d[k]), fontsize=7, color=line.get_color(),
                    textcoords="offset points", xytext=(6, 3))
    if sep_m is not None:
        ax.axhline(sep_m, color="tab:red", ls="--", lw=1.0,
                   label=f"min_separation {sep_m:.3g} m")
        top = max(top, sep_m)
    if contact_m is not None:
        ax.axhline(contact_m, color="black", ls=":", lw=1.0,
                   label=f"contact (2 x radius) {contact_m:.3g} m")
    ax.set_ylim(0.0, max(top * 1.05, 1e-3))
    _filter_activity(ax, runs)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("closest pairwise distance [m]")
    ax.set_title("Separation: the closest pair of followers")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _filter_activity(ax: plt.Axes, runs: dict[str, RunResult]) -> None:
    """Followers whose collision filter is intervening, per run, as steps on a right axis
    (runs where it never intervened are left out)."""
    active = {n: r for n, r in runs.items()
              if len(r.filter_active) == len(r.t) and any(r.filter_active)}
    if not active:
        return
    ax2 = ax.twinx()
    peak = 1
    for name, run in active.items():
        col = _COLORS.get(name) or "tab:gray"
        ax2.step(run.t, run.filter_active, where="post", color=col, lw=0.8, alpha=0.45,
                 ls="-.", label=f"{name.replace('_', ' ')}: giving way")
        peak = max(peak, max(run.filter_active))
    ax2.set_ylim(0, 3 * peak)  # keep the steps in the lower third, under the distances
    ax2.set_ylabel("followers giving way (filter active)", fontsize=8)
    ax2.legend(fontsize=7, loc="lower right")


def _separation_of(runs: dict[str, RunResult]) -> float | None:
    """The separation a run's safety statistics name (the filter was on), else None."""
    for run in runs.values():
        sep = run.safety.get("separation_m") if isinstance(run.safety, dict) else None
        if isinstance(sep, int | float) and sep > 0:
            return float(sep)
    return None


def write_figures(runs: dict[str, RunResult], goals: np.ndarray, dim: int, snapshot_t_s: float,
                  out_dir: str | os.PathLike[str], swap_run: str | None = None,
                  min_separation_m: float | None = None,
                  contact_m: float | None = None) -> Sequence[Path]:
    """Write the PNG figures for ``runs`` into ``out_dir``; returns the paths written.

    ``separation.png`` is written when a run has a ``min_distance`` series; its line at
    ``min_separation_m`` defaults to the ``separation_m`` of the runs' safety statistics
    (present when the filter ran), ``contact_m`` (2 x vehicle_radius_m) to none."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    ga_name = swap_run or next((n for n in ("with_ga", "protocol") if n in runs), None)
    if ga_name is not None:
        p = out / "swaps.png"
        _swap_figure(runs[ga_name], goals, p)
        written.append(p)
    p = out / "formation.png"
    _formation_figure(runs, goals, dim, snapshot_t_s, p)
    written.append(p)
    p = out / "lyapunov.png"
    _series_figure(runs, "v", "V(t)", "Lyapunov function V(t), eq. (8)", p)
    written.append(p)
    p = out / "formation_error.png"
    _series_figure(runs, "sum_delta_sq", "sum |delta_i|^2 [m^2]", "Global formation error", p)
    written.append(p)
    # only a run with a pair of followers has a separation to draw (one follower: -1 s)
    if any(len(r.min_distance) and len(r.min_distance) == len(r.t)
           and max(r.min_distance) >= 0 for r in runs.values()):
        p = out / "separation.png"
        sep = min_separation_m if min_separation_m is not None else _separation_of(runs)
        fig = separation_figure(runs, sep, contact_m)
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written
