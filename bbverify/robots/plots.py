"""Figures of the robot case study, like the paper's (matplotlib, Agg backend).

One colour code runs through every figure and the GIF (:data:`COLORS`):

* orange: the AC in control (its command actuated through an accepted proposal);
* green: an accepted LBC proposal (its predicted positions);
* blue: the stored sequence in control (after a rejection or while withheld);
* red: a rejected proposal (its predicted positions), and the rejection marks;
* black: velocities; grey crosses: targets; light discs of radius ``d_min / 2``
  around the agents (two discs overlap exactly when the pair is closer than
  ``d_min``).

The paper's terminal rays are drawn (dotted) only for runs that use the paper's
certificate (``certificate="paper"``); the default exact certificate does not use
rays.

* :func:`plot_trajectories`: agent paths, coloured by who was in control.
* :func:`plot_snapshots`: the scene at chosen steps with each step's proposal
  (paper, 7-agent recovery figure).
* :func:`animate`: an animated GIF of the run (PillowWriter), same colours.
* :func:`plot_reach_sets`: the reach sets of one proposal under uncertainty.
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
    "COLORS",
    "animate",
    "default_snapshot_steps",
    "plot_reach_sets",
    "plot_snapshots",
    "plot_trajectories",
    "save_figures",
]

FloatArray = NDArray[np.float64]

#: The colour of each role, shared by the PNGs and the GIF.
COLORS = {
    "ac": "tab:orange",
    "accepted": "tab:green",
    "stored": "tab:blue",
    "rejected": "tab:red",
    "velocity": "black",
    "target": "0.35",
    "path": "0.75",
    "disc": "tab:blue",
}
UNIT = "m"


def _mpl() -> Any:
    import sys

    import matplotlib

    # A fresh script or CLI process draws off-screen (Agg); a notebook keeps its
    # inline backend, so its figures show up as outputs.
    if "matplotlib.pyplot" not in sys.modules and "ipykernel" not in sys.modules:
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
    ax.set_xlabel(f"x ({UNIT})")
    ax.set_ylabel(f"y ({UNIT})")


def _uses_rays(run: RobotRun) -> bool:
    return run.scenario.certificate == "paper"


def _handles(run: RobotRun, *, proposals: bool = True, discs: bool = True) -> list[Any]:
    """Legend entries of the shared colour code."""
    from matplotlib.lines import Line2D

    h: list[Any] = [
        Line2D([], [], color=COLORS["ac"], marker="o", lw=2, label="AC in control"),
        Line2D([], [], color=COLORS["stored"], marker="o", lw=2, label="stored sequence in control"),
    ]
    if proposals:
        h += [
            Line2D([], [], color=COLORS["accepted"], marker=".", ls="", ms=7,
                   label="accepted LBC proposal (predicted)"),
            Line2D([], [], color=COLORS["rejected"], marker=".", ls="", ms=7,
                   label="rejected proposal (predicted)"),
        ]
    h.append(Line2D([], [], color=COLORS["velocity"], lw=1.2, label="velocity (1 s)"))
    h.append(Line2D([], [], color=COLORS["target"], marker="x", ls="", label="target"))
    if discs:
        h.append(_disc_handle(run))
    if _uses_rays(run):
        h.append(Line2D([], [], color="0.3", ls=":", lw=1, label="paper's terminal rays"))
    return h


def _disc_handle(run: RobotRun) -> Any:
    from matplotlib.patches import Circle

    return Circle((0, 0), 1, facecolor=COLORS["disc"], alpha=0.12, edgecolor=COLORS["disc"],
                  label=f"d_min/2 disc: overlap = closer than d_min = {run.params.d_min:g} {UNIT}")


def _certificate_text(run: RobotRun) -> str:
    if run.scenario.certificate == "paper":
        return "terminal certificate: the paper's ray test (unsound)"
    return "terminal certificate: exact closest approach of the coasting agents (no rays)"


def _discs(ax: Any, P: FloatArray, d_min: float) -> list[Any]:
    from matplotlib.patches import Circle

    out = []
    for p in P:
        c = Circle(tuple(p), d_min / 2, facecolor=COLORS["disc"], alpha=0.12,
                   edgecolor=COLORS["disc"], lw=0.6, zorder=1)
        ax.add_patch(c)
        out.append(c)
    return out


def plot_trajectories(run: RobotRun, path: str | Path | None = None, *, ax: Any = None) -> Any:
    """Agent paths coloured by who was in control; rejections marked. Returns the figure."""
    plt = _mpl()
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(6.6, 6.6))
    P = _positions(run)
    stored = np.array([s == "stored" for s in run.trace.sources])
    colors = [COLORS["stored"] if st else COLORS["ac"] for st in stored]
    for i in range(run.params.n_agents):
        segs = np.stack([P[:-1, i], P[1:, i]], axis=1)
        ax.add_collection(LineCollection(segs, colors=colors, lw=2.0, zorder=2))
    ax.scatter(P[0, :, 0], P[0, :, 1], facecolors="white", edgecolors="k", s=30, zorder=3)
    ax.scatter(run.goals[:, 0], run.goals[:, 1], marker="x", color=COLORS["target"], s=40, zorder=3)
    ax.scatter(P[-1, :, 0], P[-1, :, 1], color="k", s=18, zorder=4)
    rej = run.trace.rejections
    for k in rej:
        ax.scatter(P[k, :, 0], P[k, :, 1], marker="o", facecolors="none",
                   edgecolors=COLORS["rejected"], s=90, lw=1.2, zorder=4)
    handles = [
        Line2D([], [], color=COLORS["ac"], lw=2, label="AC in control"),
        Line2D([], [], color=COLORS["stored"], lw=2, label="stored sequence in control"),
        Line2D([], [], color="k", marker="o", mfc="white", ls="", label="start"),
        Line2D([], [], color="k", marker="o", ls="", ms=4, label="end"),
        Line2D([], [], color=COLORS["target"], marker="x", ls="", label="target"),
    ]
    if rej:
        handles.append(Line2D([], [], color=COLORS["rejected"], marker="o", mfc="none", ls="",
                              ms=9, label="where a proposal was rejected"))
    ax.set_title(
        f"{run.params.n_agents} agents, {run.trace.steps} steps of {run.params.dt:g} s, "
        f"{len(rej)} rejection{'s' if len(rej) != 1 else ''}, "
        f"min separation {run.min_separation:.3f} {UNIT} (d_min {run.params.d_min:g})",
        fontsize=9,
    )
    _frame(ax, run)
    ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.9)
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


def _status(run: RobotRun, k: int) -> str:
    proposal = run.proposals[k] if k < len(run.proposals) else None
    if proposal is not None:
        return "proposal accepted" if run.trace.accepted[k] else "proposal REJECTED"
    fault = run.trace.faults[k] if k < len(run.trace.faults) else ""
    if fault.startswith("withheld"):
        return "controllers withheld"
    return "no proposal"


def _draw_scene(ax: Any, run: RobotRun, k: int) -> None:
    """Step ``k``: path so far, discs, velocities, agents by controller, the proposal."""
    n = run.params.n_agents
    P = _positions(run)
    x = run.trace.states[k]
    Pk, Vk = agent_view(x, n)
    ax.plot(P[: k + 1, :, 0], P[: k + 1, :, 1], color=COLORS["path"], lw=1, zorder=1)
    _discs(ax, Pk, run.params.d_min)
    proposal = run.proposals[k] if k < len(run.proposals) else None
    if proposal is not None:
        accepted = bool(run.trace.accepted[k])
        roll = _rollout(run, x, proposal).reshape(-1, n, 4)
        color = COLORS["accepted"] if accepted else COLORS["rejected"]
        ax.scatter(roll[1:, :, 0].ravel(), roll[1:, :, 1].ravel(), s=6, color=color, zorder=2)
        if _uses_rays(run):
            Pend, Vend = roll[-1, :, :2], roll[-1, :, 2:]
            for i in range(n):
                ray = Pend[i] + np.outer([0.0, 30.0], Vend[i])
                ax.plot(ray[:, 0], ray[:, 1], ls=":", color=color, lw=0.9, zorder=2)
    for i in range(n):
        ax.plot([Pk[i, 0], Pk[i, 0] + Vk[i, 0]], [Pk[i, 1], Pk[i, 1] + Vk[i, 1]],
                color=COLORS["velocity"], lw=1.2, zorder=3)
    acting = run.trace.sources[k] if k < run.trace.steps else run.trace.sources[-1]
    ax.scatter(Pk[:, 0], Pk[:, 1], color=COLORS["stored" if acting == "stored" else "ac"], s=25,
               zorder=4)
    ax.scatter(run.goals[:, 0], run.goals[:, 1], marker="x", color=COLORS["target"], s=25)


def plot_snapshots(
    run: RobotRun, steps: Sequence[int] | None = None, path: str | Path | None = None
) -> Any:
    """The scene at ``steps`` with each step's proposal (green accepted, red rejected)."""
    plt = _mpl()
    steps = list(default_snapshot_steps(run) if steps is None else steps)
    fig, axes = plt.subplots(1, len(steps), figsize=(4 * len(steps), 4.9))
    axes = np.atleast_1d(axes)
    for ax, k in zip(axes, steps):
        _draw_scene(ax, run, k)
        src = "stored sequence" if run.trace.sources[k] == "stored" else "AC"
        ax.set_title(f"k = {k + 1}: {_status(run, k)}\n{src} actuates", fontsize=10)
        _frame(ax, run)
    fig.legend(handles=_handles(run), loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle(f"{run.params.n_agents} agents under Black-Box Simplex; "
                 f"{_certificate_text(run)}", fontsize=10)
    fig.tight_layout(rect=(0, 0.1, 1, 0.97))
    if path is not None:
        fig.savefig(path, dpi=110, bbox_inches="tight")
    return fig


def animate(run: RobotRun, path: str | Path, *, fps: int = 8) -> Path:
    """Write an animated GIF of the run, in the colours of :data:`COLORS`.

    Frame ``k`` shows the state ``x_k``, the ``d_min / 2`` discs, who actuates step
    ``k``, and step ``k``'s proposal (green accepted, red rejected).
    """
    plt = _mpl()
    from matplotlib.animation import FuncAnimation, PillowWriter

    P = _positions(run)
    steps = run.trace.steps
    fig, ax = plt.subplots(figsize=(6, 6.6))
    fig.subplots_adjust(bottom=0.24, top=0.95)

    def update(k: int) -> list[Any]:
        ax.clear()
        kk = min(k, steps - 1) if steps else 0
        if steps and k < steps:
            _draw_scene(ax, run, kk)
            status = _status(run, kk)
            src = "stored sequence" if run.trace.sources[kk] == "stored" else "AC"
        else:
            ax.plot(P[:, :, 0], P[:, :, 1], color=COLORS["path"], lw=1)
            _discs(ax, P[-1], run.params.d_min)
            ax.scatter(P[-1, :, 0], P[-1, :, 1], color="k", s=25, zorder=4)
            status, src = "end of run", "-"
        _frame(ax, run)
        # Step numbers as in the summary table and the snapshots: step k = 1, 2, ...
        # decides at state x_(k-1), at t = (k - 1) dt.
        step = f"k = {k + 1}" if k < steps else f"after k = {steps}"
        ax.set_title(f"{step} (t = {k * run.params.dt:.1f} s): {status}; {src} actuates",
                     fontsize=9)
        return []

    fig.legend(handles=_handles(run), loc="lower center", ncol=2, fontsize=7, frameon=False)
    anim = FuncAnimation(fig, update, frames=len(P), blit=False)
    path = Path(path)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path


def plot_reach_sets(run: RobotRun, checker: Any, k: int, path: str | Path | None = None,
                    *, title: str | None = None) -> Any:
    """Reach sets of step ``k``'s proposal: one polygon per agent and step (paper fig.).

    The deterministic rollout of the proposal from the state the DM saw is drawn as
    dots; the black polygons are every agent's reachable positions under the
    checker's uncertainty (sound over-approximations from the reach library).
    """
    from matplotlib.lines import Line2D

    from bbverify.robots.uncertain import reach_sets
    from bbverify.sequence import CommandSequence

    plt = _mpl()
    proposal = run.proposals[k]
    if proposal is None:
        raise ValueError(f"k: step {k} has no proposal")
    x = run.trace.states[k] if run.observed is None else run.observed[k]
    sets = reach_sets(checker, x, proposal)
    roll = _rollout(run, x, proposal).reshape(len(proposal) + 1, run.params.n_agents, 4)
    fig, ax = plt.subplots(figsize=(6.6, 6.6))
    for step in sets:
        for verts in step:
            closed = np.vstack([verts, verts[:1]])
            ax.plot(closed[:, 0], closed[:, 1], color="k", lw=0.7)
    verdict = checker.check(x, CommandSequence(proposal)).verdict.name
    color = COLORS["accepted"] if verdict == "SAFE" else COLORS["rejected"]
    ax.scatter(roll[1:, :, 0].ravel(), roll[1:, :, 1].ravel(), s=6, color=color, zorder=3)
    ax.scatter(roll[0, :, 0], roll[0, :, 1], s=28, color=COLORS["ac"], zorder=4)
    _discs(ax, roll[0, :, :2], run.params.d_min)
    ax.scatter(run.goals[:, 0], run.goals[:, 1], marker="x", color=COLORS["target"], s=30)
    handles = [
        Line2D([], [], color="k", lw=0.9,
               label="reachable positions per agent and step (over-approximation)"),
        Line2D([], [], color=color, marker=".", ls="", ms=7,
               label=f"deterministic rollout of the proposal ({verdict}: "
                     f"{'accepted' if verdict == 'SAFE' else 'rejected'})"),
        Line2D([], [], color=COLORS["ac"], marker="o", ls="", label="state the DM saw"),
        Line2D([], [], color=COLORS["target"], marker="x", ls="", label="target"),
        _disc_handle(run),
    ]
    ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.9)
    ax.set_title(title or f"reach sets of the proposal at k = {k + 1}: {verdict}, "
                 f"{len(proposal)} steps", fontsize=10)
    ax.set_aspect("equal")
    ax.grid(alpha=0.2)
    ax.set_xlabel(f"x ({UNIT})")
    ax.set_ylabel(f"y ({UNIT})")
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
