"""Figures of aircraft runs: top view at the closest approach, and an animated GIF."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from bbverify.aircraft.system import AircraftRun

__all__ = ["animate_run", "plot_closest_approach"]


def _axes_limits(run: AircraftRun) -> tuple[tuple[float, float], tuple[float, float]]:
    east, north = run.positions[..., 1], run.positions[..., 0]
    pad = 0.05 * max(np.ptp(east), np.ptp(north), 1.0)
    return (east.min() - pad, east.max() + pad), (north.min() - pad, north.max() + pad)


def _draw(ax, run: AircraftRun, k: int, *, future: bool = True) -> None:
    from matplotlib.markers import MarkerStyle
    from matplotlib.transforms import Affine2D

    pos, psi = run.positions, run.headings
    n = pos.shape[1]
    dist = np.hypot(*(pos[k][:, None, :] - pos[k][None, :, :]).transpose(2, 0, 1))
    dist[np.arange(n), np.arange(n)] = np.inf
    i, j = np.unravel_index(int(np.argmin(dist)), dist.shape)
    for a in range(n):
        red = n > 1 and a in (i, j)
        color = "tab:red" if red else "tab:blue"
        ax.plot(pos[: k + 1, a, 1], pos[: k + 1, a, 0], "-", color=color, lw=1.2 if red else 0.8)
        if future:
            ax.plot(pos[k:, a, 1], pos[k:, a, 0], ":", color=color, lw=0.8, alpha=0.8)
        # An aircraft glyph pointing along the heading (psi from north, clockwise).
        marker = MarkerStyle("^")
        marker._transform = marker.get_transform() + Affine2D().rotate(-psi[k, a])
        ax.plot(pos[k, a, 1], pos[k, a, 0], marker=marker, color=color, ms=10, ls="none")
    if n > 1:
        ax.plot(pos[k, [i, j], 1], pos[k, [i, j], 0], "-", color="tab:red", lw=0.6, alpha=0.6)
        ax.text(0.98, 0.02, f"closest: {dist[i, j]:.0f} ft (aircraft {i}-{j})", transform=ax.transAxes,
                ha="right", va="bottom", fontsize=10, color="tab:red",
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"})
    ax.set_aspect("equal")
    ax.set_xlabel("east (ft)")
    ax.set_ylabel("north (ft)")


def plot_closest_approach(run: AircraftRun, path: str | Path) -> Path:
    """Top view at the time of closest approach (closest pair red; past solid, future dotted)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dmin, tmin, _, _ = run.min_separation
    k = int(np.argmin(np.abs(run.times - tmin)))
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.2), gridspec_kw={"width_ratios": [1.25, 1]})
    _draw(axes[0], run, k)
    (xl, yl) = _axes_limits(run)
    axes[0].set_xlim(*xl)
    axes[0].set_ylim(*yl)
    axes[0].set_title(f"{run.label}: t = {tmin:.1f} s")
    _draw(axes[1], run, k)
    c = run.positions[k].mean(axis=0)
    half = max(3 * (dmin if math.isfinite(dmin) else 1000.0), 8000.0)
    near = run.positions[k]
    d_c = np.hypot(near[:, 0] - c[0], near[:, 1] - c[1])
    center = near[int(np.argmin(d_c))] if near.shape[0] else c
    pair_mid = near[[run.min_separation[2], run.min_separation[3]]].mean(axis=0)
    center = pair_mid if near.shape[0] > 1 else center
    axes[1].set_xlim(center[1] - half, center[1] + half)
    axes[1].set_ylim(center[0] - half, center[0] + half)
    axes[1].set_title("zoomed on the closest pair")
    if math.isfinite(run.safety_distance):
        circ = plt.Circle((pair_mid[1], pair_mid[0]), run.safety_distance / 2, fill=False, ls="--",
                          color="gray", lw=0.8)
        axes[1].add_patch(circ)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def animate_run(run: AircraftRun, path: str | Path, *, frames: int = 80, fps: int = 12) -> Path:
    """An animated GIF of the whole run (past solid, no future)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    (xl, yl) = _axes_limits(run)
    ks = np.linspace(0, run.positions.shape[0] - 1, frames).astype(int)

    def update(f: int) -> None:
        ax.clear()
        _draw(ax, run, int(ks[f]), future=False)
        ax.set_xlim(*xl)
        ax.set_ylim(*yl)
        ax.set_title(f"{run.label}\nt = {run.times[ks[f]]:.0f} s")
        fig.subplots_adjust(left=0.16, right=0.97, bottom=0.1, top=0.9)

    anim = FuncAnimation(fig, update, frames=len(ks))
    path = Path(path)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path
