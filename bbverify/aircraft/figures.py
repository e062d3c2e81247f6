"""Figures of aircraft runs: top view at the closest approach, and an animated GIF.

Colours: the closest pair red, the other aircraft blue; flown paths solid, the
rest of the run dotted; the dashed circle has the DM's safety distance as its
diameter (the closest pair sits on it when exactly at the safety distance).
"""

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


def _mpl():  # type: ignore[no-untyped-def]
    import sys

    import matplotlib

    # A notebook keeps its inline backend; a script or CLI draws off-screen.
    if "matplotlib.pyplot" not in sys.modules and "ipykernel" not in sys.modules:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _legend(ax, run: AircraftRun, *, future: bool = True, safety: bool = True) -> None:  # type: ignore[no-untyped-def]
    from matplotlib.lines import Line2D

    h = [Line2D([], [], color="tab:red", marker="^", lw=1.2, label="closest pair"),
         Line2D([], [], color="tab:blue", marker="^", lw=0.8, label="other aircraft"),
         Line2D([], [], color="0.3", lw=1, label="flown")]
    if future:
        h.append(Line2D([], [], color="0.3", lw=0.8, ls=":", label="rest of the run"))
    if safety and math.isfinite(run.safety_distance):
        h.append(Line2D([], [], color="gray", lw=0.8, ls="--",
                        label=f"safety distance {run.safety_distance:.0f} ft (circle diameter)"))
    ax.legend(handles=h, loc="best", fontsize=7, framealpha=0.85)


def _few_ticks(ax) -> None:  # type: ignore[no-untyped-def]
    from matplotlib.ticker import MaxNLocator

    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(MaxNLocator(nbins=4))
    ax.ticklabel_format(style="plain", useOffset=False)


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
    """Top view at the time of closest approach (closest pair red; past solid, future dotted).

    The right panel zooms on the closest pair: a window a few safety distances (or
    minimum separations) wide, never wider than the left panel's view.
    """
    plt = _mpl()

    dmin, tmin, _, _ = run.min_separation
    k = int(np.argmin(np.abs(run.times - tmin)))
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.2), gridspec_kw={"width_ratios": [1.25, 1]})
    _draw(axes[0], run, k)
    (xl, yl) = _axes_limits(run)
    axes[0].set_xlim(*xl)
    axes[0].set_ylim(*yl)
    axes[0].set_title(f"{run.label}: t = {tmin:.1f} s", fontsize=10)
    _few_ticks(axes[0])
    _legend(axes[0], run)
    _draw(axes[1], run, k)
    near = run.positions[k]
    pair_mid = (near[[run.min_separation[2], run.min_separation[3]]].mean(axis=0)
                if near.shape[0] > 1 else near.mean(axis=0))
    safety = run.safety_distance if math.isfinite(run.safety_distance) else 0.0
    full_half = 0.5 * max(xl[1] - xl[0], yl[1] - yl[0])
    # A few safety distances around the pair, wide enough to hold the pair, and
    # never wider than the full view (a zoom never zooms out).
    half = min(max(2.5 * max(safety, 500.0), 0.75 * (dmin if math.isfinite(dmin) else 0.0)),
               full_half)
    axes[1].set_xlim(pair_mid[1] - half, pair_mid[1] + half)
    axes[1].set_ylim(pair_mid[0] - half, pair_mid[0] + half)
    axes[1].set_title(f"zoom on the closest pair ({2 * half:,.0f} ft wide)", fontsize=10)
    _few_ticks(axes[1])
    if math.isfinite(run.safety_distance):
        circ = plt.Circle((pair_mid[1], pair_mid[0]), run.safety_distance / 2, fill=False, ls="--",
                          color="gray", lw=0.8)
        axes[1].add_patch(circ)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _in_control(run: AircraftRun, t: float) -> str:
    """``": AC in control"`` or ``": stored sequence in control"`` at time ``t`` (BSA runs),
    in the words of the robots' figures; "" for the original system."""
    tr = run.trace
    if tr is None or tr.steps == 0:
        return ""
    period = float(run.times[-1]) / tr.steps if tr.steps else 2.0
    k = min(int(t // period), tr.steps - 1)
    src = "AC" if tr.sources[k] == "advanced" else "stored sequence"
    rejected = " (proposal rejected)" if k in tr.rejections else ""
    return f": {src} in control{rejected}"


def animate_run(run: AircraftRun, path: str | Path, *, frames: int = 80, fps: int = 12) -> Path:
    """An animated GIF of the whole run (past solid, no future), colours as in the PNG."""
    plt = _mpl()
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    (xl, yl) = _axes_limits(run)
    ks = np.linspace(0, run.positions.shape[0] - 1, frames).astype(int)

    def update(f: int) -> None:
        ax.clear()
        _draw(ax, run, int(ks[f]), future=False)
        ax.set_xlim(*xl)
        ax.set_ylim(*yl)
        t = float(run.times[ks[f]])
        ax.set_title(f"{run.label}\nt = {t:.0f} s{_in_control(run, t)}", fontsize=10)
        _few_ticks(ax)
        _legend(ax, run, future=False, safety=False)
        fig.subplots_adjust(left=0.16, right=0.97, bottom=0.1, top=0.9)

    anim = FuncAnimation(fig, update, frames=len(ks))
    path = Path(path)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path
