"""Plots of one flight: `trajectories.png` (like the paper's Figures 8-13) and
`formation_error.png` (like Figure 7).

Figures are built on `matplotlib.figure.Figure` and rendered with the Agg canvas directly, so
nothing here touches pyplot's global state or needs a display.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from guidance.core.scenario import Scenario
from guidance.metrics import (
    arrival_times,
    clearance_series,
    formation_error_series,
    separation_series,
    tracking_error_series,
)
from guidance.trajectory import Trajectory

SNAPSHOT_EVERY_S = 2.0  # formation snapshots along the paths, as in the paper's figures
DPI = 150


# tab10 without its red (kept for safety circles and contacts) and its grey (obstacles)
_PALETTE = (0, 1, 2, 4, 5, 6, 8, 9)
SAFETY_COLOUR = "tab:red"


def _colours(n: int) -> list[Any]:
    from matplotlib import colormaps

    if n <= len(_PALETTE):
        tab = colormaps["tab10"]
        return [tab(k) for k in _PALETTE[:n]]
    cmap = colormaps["viridis"]
    return [cmap(k / max(1, n - 1)) for k in range(n)]


def _save(fig: Figure, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(out, dpi=DPI, metadata={"Software": None})
    return out


def _fmt(value: Any, unit: str = "", digits: int = 2) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}{unit}"


def _summary_line(metrics: Mapping[str, Any] | None) -> str:
    if not metrics:
        return ""
    reached = (
        f"all reached in {_fmt(metrics.get('time_to_target_s'), ' s', 1)}"
        if metrics.get("reached")
        else f"reached {metrics.get('arrived_count', 0)}/{len(metrics.get('ids', []))}"
    )
    return (
        f"{reached}  |  collisions {metrics.get('collisions', 0)}  |  "
        f"min clearance {_fmt(metrics.get('min_clearance_m'), ' m')}  |  "
        f"min separation {_fmt(metrics.get('min_separation_m'), ' m')}"
    )


def _snapshots(tr: Trajectory) -> list[int]:
    """Sample indices every SNAPSHOT_EVERY_S, skipping those where the fleet has hardly moved
    since the last one kept (a stalled formation would otherwise pile up its graph)."""
    dt = float(np.median(np.diff(tr.t))) if tr.t.shape[0] > 1 else 1.0
    step = max(1, round(SNAPSHOT_EVERY_S / dt))
    kept = [0]
    for k in range(step, tr.t.shape[0], step):
        moved = np.hypot(*(tr.q[k] - tr.q[kept[-1]]).T)
        if float(np.mean(moved)) >= 0.5:
            kept.append(k)
    return kept


def _stall_marks(tr: Trajectory) -> np.ndarray[Any, np.dtype[np.float64]]:
    """Positions of stall detections (Algorithm 1), one mark per place (0.3 m apart)."""
    marks: list[np.ndarray[Any, np.dtype[np.float64]]] = []
    for ev in tr.events:
        if ev.kind != "stall" or not 0 <= ev.aircraft < tr.n:
            continue
        k = min(int(np.searchsorted(tr.t, ev.t)), tr.t.shape[0] - 1)
        p = tr.q[k, ev.aircraft]
        if all(float(np.hypot(*(p - m))) > 0.3 for m in marks):
            marks.append(p)
    return np.array(marks, dtype=np.float64).reshape(-1, 2)


def plot_trajectories(
    scenario: Scenario,
    trajectory: Trajectory,
    path: str | Path,
    *,
    title: str | None = None,
    metrics: Mapping[str, Any] | None = None,
    obstacle_ids: list[str] | None = None,
) -> Path:
    """Paths, obstacles with their limit-safety circles, starts, slots, target; like Figs 8-13."""
    tr = trajectory
    f = scenario.formation
    obs = scenario.obstacles
    m_s = scenario.params.m_s_m
    colours = _colours(tr.n)

    fig = Figure(figsize=(9.2, 7.4))
    ax = fig.add_subplot(1, 1, 1)
    ax.set_aspect("equal")
    ax.grid(True, color="0.9", linewidth=0.6)
    ax.set_axisbelow(True)

    # obstacles: the physical disc, and the limit-safety circle d_lim = r + m_s (spec 1.1)
    names = obstacle_ids if obstacle_ids is not None else [f"o{k + 1}" for k in range(obs.m)]
    for c, r, name in zip(obs.centre, obs.radius, names, strict=True):
        ax.add_patch(Circle(tuple(c), r, facecolor="0.55", edgecolor="0.25", lw=0.8, zorder=2))
        ax.text(
            float(c[0]),
            float(c[1]),
            name,
            color="white",
            fontsize=7,
            ha="center",
            va="center",
            zorder=2.5,
        )
        ax.add_patch(
            Circle(
                tuple(c), r + m_s, fill=False, edgecolor=SAFETY_COLOUR, ls="--", lw=0.9, zorder=2
            )
        )

    # the virtual navigation point q_gamma
    ax.plot(tr.gamma[:, 0], tr.gamma[:, 1], color="0.6", lw=0.8, ls=":", zorder=3)

    # formation snapshots: graph edges and positions every SNAPSHOT_EVERY_S
    snaps = _snapshots(tr)
    edges = np.argwhere(f.adjacency > 0)
    for k in snaps:
        for i, j in edges:
            ax.plot(
                [tr.q[k, i, 0], tr.q[k, j, 0]],
                [tr.q[k, i, 1], tr.q[k, j, 1]],
                color="0.82",
                lw=0.5,
                zorder=3,
            )

    for i, name in enumerate(tr.ids):
        col = colours[i]
        lw = 1.8 if i == f.leader else 1.2
        label = f"{name} (leader)" if i == f.leader else name
        ax.plot(tr.q[:, i, 0], tr.q[:, i, 1], color=col, lw=lw, label=label, zorder=4)
        ax.plot(tr.q[snaps, i, 0], tr.q[snaps, i, 1], "o", color=col, ms=2.5, zorder=5)
        ax.plot(*tr.q[0, i], "o", mfc="white", mec=col, mew=1.4, ms=6, zorder=6)
        ax.plot(*f.goals[i], "x", color=col, ms=7, mew=1.6, zorder=6)
        # the final heading, as an arrow
        head = tr.q[-1, i]
        psi = float(tr.psi[-1, i])
        ax.annotate(
            "",
            xy=(head[0] + 0.45 * np.cos(psi), head[1] + 0.45 * np.sin(psi)),
            xytext=(head[0], head[1]),
            arrowprops={"arrowstyle": "-|>", "color": col, "lw": 1.2},
            zorder=6,
        )

    # contacts: where an aircraft touched an obstacle or another aircraft
    if obs.m:
        hit = np.any(clearance_series(scenario, tr) < 0.0, axis=2)
        if np.any(hit):
            k_t, k_i = np.nonzero(hit)
            ax.plot(tr.q[k_t, k_i, 0], tr.q[k_t, k_i, 1], ".", color=SAFETY_COLOUR, ms=3, zorder=7)
    if tr.n > 1:
        close = np.any(separation_series(tr) < scenario.params.d_coll_u_m, axis=2)
        if np.any(close):
            k_t, k_i = np.nonzero(close)
            ax.plot(tr.q[k_t, k_i, 0], tr.q[k_t, k_i, 1], ".", color="magenta", ms=3, zorder=7)

    # stall detections (Algorithm 1), where they happened
    stalls = _stall_marks(tr)
    if stalls.shape[0]:
        ax.plot(stalls[:, 0], stalls[:, 1], "D", mfc="none", mec="black", ms=6, mew=1.0, zorder=7)

    ax.plot(*f.target, "*", color="gold", mec="black", mew=0.7, ms=15, zorder=8)

    # frame everything: paths, slots, obstacles and their safety circles
    pts = [tr.q.reshape(-1, 2), f.goals, f.target[None, :]]
    lo = np.min(np.concatenate(pts), axis=0)
    hi = np.max(np.concatenate(pts), axis=0)
    if obs.m:
        lo = np.minimum(lo, np.min(obs.centre - (obs.radius + m_s)[:, None], axis=0))
        hi = np.maximum(hi, np.max(obs.centre + (obs.radius + m_s)[:, None], axis=0))
    pad = 0.06 * float(np.max(hi - lo)) + 0.5
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")

    handles, _ = ax.get_legend_handles_labels()
    grey = "0.3"
    handles += [
        Line2D([], [], marker="o", ls="", mfc="white", mec=grey, label="start"),
        Line2D([], [], marker="x", ls="", color=grey, label="slot $g_i$"),
        Line2D([], [], marker="*", ls="", color="gold", mec="black", ms=11, label="target $q_T$"),
        Line2D([], [], color="0.6", ls=":", label=r"virtual point $q_\gamma$"),
        Line2D(
            [],
            [],
            color="0.82",
            lw=0.8,
            marker="o",
            ms=2.5,
            mfc=grey,
            mec=grey,
            label=f"formation every {SNAPSHOT_EVERY_S:g} s",
        ),
    ]
    if stalls.shape[0]:
        handles.append(
            Line2D([], [], marker="D", ls="", mfc="none", mec="black", label="stall detected")
        )
    if obs.m:
        handles += [
            Circle((0, 0), 1, facecolor="0.55", edgecolor="0.25", label="obstacle"),
            Line2D(
                [], [], color=SAFETY_COLOUR, ls="--", label=f"limit safety circle (r + {m_s:g} m)"
            ),
        ]
    ax.legend(
        handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False
    )

    head_title = title or "Formation trajectories"
    ax.set_title(
        f"{head_title}\nmethod {scenario.method}, plant {scenario.plant}, "
        f"navigation {scenario.params.nav_mode}",
        fontsize=10,
    )
    summary = _summary_line(metrics)
    if summary:
        fig.text(0.5, 0.01, summary, ha="center", va="bottom", fontsize=8, color="0.2")
    fig.tight_layout(rect=(0.0, 0.03, 1.0, 1.0))
    return _save(fig, path)


def plot_formation_error(
    scenario: Scenario,
    trajectory: Trajectory,
    path: str | Path,
    *,
    title: str | None = None,
) -> Path:
    """Eq 23 formation error per follower and its max e_F(t), and the tracking error; Fig. 7."""
    tr = trajectory
    f = scenario.formation
    colours = _colours(tr.n)
    rel = tr.q - tr.q[:, f.leader : f.leader + 1, :] - f.eps[None, :, :]
    per = np.hypot(rel[..., 0], rel[..., 1])  # (T, N): ||q_i - q_l - eps_i||
    e_f = formation_error_series(scenario, tr)
    e_t = tracking_error_series(scenario, tr)
    arrival = arrival_times(scenario, tr)

    fig = Figure(figsize=(8.0, 6.4))
    ax1 = fig.add_subplot(2, 1, 1)
    ax2 = fig.add_subplot(2, 1, 2, sharex=ax1)
    for i, name in enumerate(tr.ids):
        if i != f.leader:
            ax1.plot(tr.t, per[:, i], color=colours[i], lw=1.0, label=name)
        ax2.plot(
            tr.t,
            e_t[:, i],
            color=colours[i],
            lw=1.6 if i == f.leader else 1.0,
            label=f"{name} (leader)" if i == f.leader else name,
        )
    ax1.plot(tr.t, e_f, color="black", lw=1.6, ls="--", label=r"$e_F(t)$ = max")
    for ax in (ax1, ax2):
        for i, t_arr in enumerate(arrival):
            if np.isfinite(t_arr):
                ax.axvline(t_arr, color=colours[i], lw=0.6, ls=":")
        ax.grid(True, color="0.9", linewidth=0.6)
        ax.set_ylim(bottom=0.0)
        ax.legend(loc="upper right", fontsize=7.5, ncol=2, framealpha=0.9)
    ax1.set_ylabel(r"$\|q_i - q_l - \varepsilon_i\|$ (m)")
    ax1.set_title(
        (title or "Formation error")
        + f"\nformation error (eq 23), method {scenario.method}, plant {scenario.plant}",
        fontsize=10,
    )
    ax2.set_ylabel(r"$\|q_i - q_\gamma - \varepsilon_i\|$ (m)")
    ax2.set_xlabel("time (s)  -  dotted: arrival at the slot")
    ax2.set_title(
        r"tracking error: distance from the moving slot $q_\gamma + \varepsilon_i$", fontsize=9
    )
    ax2.set_xlim(float(tr.t[0]), float(tr.t[-1]))
    fig.tight_layout()
    return _save(fig, path)
