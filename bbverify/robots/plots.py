"""Figures of the robot case study, like the paper's (matplotlib, Agg backend).

* :func:`plot_trajectories`: agent paths in grey, segments driven by the stored
  sequence in blue, starts as red dots, targets as blue crosses (paper, fig. of the
  12-agent stress test).
* :func:`plot_snapshots`: the scene at chosen steps with the proposal's predicted
  positions, green for an accepted proposal and blue for a rejected one, velocities
  as blue lines and the terminal rays as dotted lines (paper, 7-agent recovery
  figure).
* :func:`animate`: an animated GIF of the run (PillowWriter).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.robots.model import agent_view, robot_plant
from bbverify.robots.system import RobotRun

__all__ = [
    "animate",
    "default_snapshot_steps",
    "plot_reach_sets",
    "plot_snapshots",
    "plot_trajectories",
    "save_figures",
]

FloatArray = NDArray[np.float64]


def _mpl() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _positions(run: RobotRun) -> FloatArray:
    n = run.params.n_agents
    return run.trace.states.reshape(len(run.trace.states), n, 4)[:, :, :2]


def _frame(ax: Any, run: RobotRun) -> None:
    r = run.params.radius
    ax.set_xlim(-1.5 * r, 1.5 * r)
    ax.set_ylim(-1.5 * r, 1.5 * r)
    ax.set_aspect("equal")
    ax.grid(alpha=0.2)


def plot_trajectories(run: RobotRun, path: str | Path | None = None, *, ax: Any = None) -> Any:
    """Agent paths; stored-sequence segments in blue. Returns the figure."""
    plt = _mpl()
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 6))
    P = _positions(run)
    stored = np.array([s == "stored" for s in run.trace.sources])
    for i in range(run.params.n_agents):
        ax.plot(P[:, i, 0], P[:, i, 1], color="0.6", lw=1.2, zorder=1)
        for k in np.flatnonzero(stored):
            ax.plot(P[k:k + 2, i, 0], P[k:k + 2, i, 1], color="tab:blue", lw=2.4, zorder=2)
    ax.scatter(P[0, :, 0], P[0, :, 1], color="tab:red", s=30, zorder=3, label="start")
    ax.scatter(run.goals[:, 0], run.goals[:, 1], marker="x", color="tab:blue", s=40,
               zorder=3, label="target")
    ax.scatter(P[-1, :, 0], P[-1, :, 1], facecolors="none", edgecolors="k", s=40,
               zorder=3, label="final")
    ax.plot([], [], color="tab:blue", lw=2.4, label="stored sequence")
    rej = run.trace.rejections
    ax.set_title(
        f"{run.params.n_agents} agents, {run.trace.steps} steps, {len(rej)} rejections, "
        f"min sep {run.min_separation:.3f}"
    )
    _frame(ax, run)
    ax.legend(loc="upper right", fontsize=7)
    fig = fig or ax.figure
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig


def _rollout(run: RobotRun, x: FloatArray, commands: FloatArray) -> FloatArray:
    plant = robot_plant(run.params)
    out = [x]
    for u in commands:
        x = plant.step(x, u)
        out.append(x)
    return np.array(out)


def default_snapshot_steps(run: RobotRun) -> list[int]:
    """Steps for :func:`plot_snapshots`: start, before and at the first rejection, end."""
    rej = run.trace.rejections
    last = run.trace.steps - 1
    if rej:
        k = rej[0]
        return sorted({0, max(k - 1, 0), k, last})
    return sorted({0, last // 3, 2 * last // 3, last})


def plot_snapshots(
    run: RobotRun, steps: Sequence[int] | None = None, path: str | Path | None = None
) -> Any:
    """The scene at ``steps`` with each step's proposal (green accepted, blue rejected)."""
    plt = _mpl()
    steps = list(default_snapshot_steps(run) if steps is None else steps)
    n = run.params.n_agents
    fig, axes = plt.subplots(1, len(steps), figsize=(4 * len(steps), 4.2))
    axes = np.atleast_1d(axes)
    P = _positions(run)
    for ax, k in zip(axes, steps):
        x = run.trace.states[k]
        Pk, Vk = agent_view(x, n)
        ax.plot(P[: k + 1, :, 0], P[: k + 1, :, 1], color="0.7", lw=1)
        proposal = run.proposals[k] if k < len(run.proposals) else None
        status = "no proposal"
        if proposal is not None:
            accepted = bool(run.trace.accepted[k])
            status = "accepted" if accepted else "REJECTED"
            roll = _rollout(run, x, proposal).reshape(-1, n, 4)
            color = "tab:green" if accepted else "tab:blue"
            ax.scatter(roll[1:, :, 0].ravel(), roll[1:, :, 1].ravel(), s=6, color=color)
            Pend, Vend = roll[-1, :, :2], roll[-1, :, 2:]
            for i in range(n):
                ray = Pend[i] + np.outer([0.0, 30.0], Vend[i])
                ax.plot(ray[:, 0], ray[:, 1], ls=":", color="tab:red" if not accepted else "tab:green", lw=0.9)
        for i in range(n):
            ax.plot([Pk[i, 0], Pk[i, 0] + Vk[i, 0]], [Pk[i, 1], Pk[i, 1] + Vk[i, 1]], color="tab:blue", lw=1.5)
        ax.scatter(Pk[:, 0], Pk[:, 1], color="tab:red", s=25, zorder=3)
        ax.scatter(run.goals[:, 0], run.goals[:, 1], marker="x", color="tab:blue", s=25)
        ax.set_title(f"k = {k + 1}: {status}", fontsize=10)
        _frame(ax, run)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110, bbox_inches="tight")
    return fig


def animate(run: RobotRun, path: str | Path, *, fps: int = 8) -> Path:
    """Write an animated GIF of the run; stored-sequence steps are drawn in blue."""
    plt = _mpl()
    from matplotlib.animation import FuncAnimation, PillowWriter

    P = _positions(run)
    sources = run.trace.sources
    fig, ax = plt.subplots(figsize=(5, 5))
    _frame(ax, run)
    ax.scatter(run.goals[:, 0], run.goals[:, 1], marker="x", color="tab:blue", s=30)
    trails = [ax.plot([], [], color="0.6", lw=1)[0] for _ in range(run.params.n_agents)]
    dots = ax.scatter(P[0, :, 0], P[0, :, 1], color="tab:red", s=40, zorder=3)
    title = ax.set_title("")

    def update(k: int) -> list[Any]:
        for i, line in enumerate(trails):
            line.set_data(P[: k + 1, i, 0], P[: k + 1, i, 1])
        dots.set_offsets(P[k])
        src = sources[k - 1] if k > 0 else "advanced"
        dots.set_color("tab:blue" if src == "stored" else "tab:red")
        title.set_text(f"k = {k}  ({'stored sequence' if src == 'stored' else 'AC'})")
        return [*trails, dots, title]

    anim = FuncAnimation(fig, update, frames=len(P), blit=False)
    path = Path(path)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path


def plot_reach_sets(run: RobotRun, checker: Any, k: int, path: str | Path | None = None) -> Any:
    """Reach sets of step ``k``'s proposal: one polygon per agent and step (paper fig.).

    The deterministic rollout of the proposal from the state the DM saw is drawn as
    dots; the black polygons are every agent's reachable positions under the
    checker's uncertainty (sound over-approximations from the reach library).
    """
    from bbverify.robots.uncertain import reach_sets
    from bbverify.sequence import CommandSequence

    plt = _mpl()
    proposal = run.proposals[k]
    if proposal is None:
        raise ValueError(f"k: step {k} has no proposal")
    x = run.trace.states[k] if run.observed is None else run.observed[k]
    sets = reach_sets(checker, x, proposal)
    roll = _rollout(run, x, proposal).reshape(len(proposal) + 1, run.params.n_agents, 4)
    fig, ax = plt.subplots(figsize=(6, 6))
    for step in sets:
        for verts in step:
            closed = np.vstack([verts, verts[:1]])
            ax.plot(closed[:, 0], closed[:, 1], color="k", lw=0.7)
    ax.scatter(roll[:, :, 0].ravel(), roll[:, :, 1].ravel(), s=5, color="tab:green", zorder=3)
    ax.scatter(roll[0, :, 0], roll[0, :, 1], s=25, color="tab:red", zorder=4)
    verdict = checker.check(x, CommandSequence(proposal)).verdict.name
    ax.set_title(f"reach sets of the proposal at k = {k + 1}: {verdict}, {len(proposal)} steps")
    ax.set_aspect("equal")
    ax.grid(alpha=0.2)
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig


def save_figures(run: RobotRun, out: str | Path, *, gif: bool = True, stem: str | None = None) -> list[Path]:
    """Write the trajectory and snapshot PNGs (and the GIF) into ``out``."""
    plt = _mpl()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stem = stem or f"robots_{run.params.n_agents}"
    written = []
    fig = plot_trajectories(run, out / f"{stem}_trajectories.png")
    plt.close(fig)
    written.append(out / f"{stem}_trajectories.png")
    fig = plot_snapshots(run, path=out / f"{stem}_snapshots.png")
    plt.close(fig)
    written.append(out / f"{stem}_snapshots.png")
    if gif:
        written.append(animate(run, out / f"{stem}.gif"))
    return written
