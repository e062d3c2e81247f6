"""Classical Simplex versus Black-Box Simplex on a constrained double integrator.

The plant is a cart on a rail, ``p+ = p + dt v + dt^2/2 a``, ``v+ = v + dt a``
(``dt = 0.1``), with position, speed and input limits ``|p| <= 1``, ``|v| <= 1``,
``|a| <= 1``: linear dynamics and linear constraints, where classical Simplex
applies. Both architectures get the same unverified AC (:class:`TrackingAC`), a
PD controller that chases a sinusoidal reference of amplitude 1.2 (beyond the rail)
with seeded noise; alone it leaves the admissible set. Both get the same verified
feedback ``K`` and invariant ellipsoid ``E`` (:func:`synthesize_lyapunov`):

* classical Simplex applies the AC's command when the next state stays in ``E``,
  else ``K``;
* Black-Box Simplex accepts the proposal ``[z, sat(G x) .., engage K]`` of
  :class:`~bbverify.lyapunov.checker.EllipsoidLBC` when its rollout stays
  admissible and ends in ``E`` (a kernel-checked Lyapunov terminal certificate);
  its states may leave ``E``, only the admissible box binds them.

:func:`compare` runs both (and the AC alone) over seeds and returns the rows of
the comparison table; :func:`plot_comparison` draws one seed's trajectories in the
phase plane with ``E`` and the box.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.architecture import BlackBoxSimplex
from bbverify.decision import DecisionModule
from bbverify.kernel.lyapunov import ConstrainedLinearSystem, LyapunovCertificate
from bbverify.lyapunov.checker import EllipsoidLBC, LyapunovChecker
from bbverify.lyapunov.synthesis import synthesize_lyapunov
from bbverify.plant import FeedbackModePlant
from bbverify.sequence import CommandSequence
from bbverify.simplex import ClassicalSimplex
from bbverify.trace import Trace

__all__ = [
    "ComparisonRow",
    "Scene",
    "TrackingAC",
    "compare",
    "double_integrator",
    "format_table",
    "plot_comparison",
    "run_ac_alone",
]

FloatArray = NDArray[np.float64]


def double_integrator(dt: float = 0.1, p_max: float = 1.0, v_max: float = 1.0, a_max: float = 1.0) -> ConstrainedLinearSystem:
    """The cart: state ``(p, v)``, input ``a``, box limits on all three."""
    return ConstrainedLinearSystem(
        A=np.array([[1.0, dt], [0.0, 1.0]]),
        B=np.array([[0.5 * dt * dt], [dt]]),
        H=np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]),
        h=np.array([p_max, p_max, v_max, v_max]),
        umax=np.array([a_max]),
        names=("p_max", "p_min", "v_max", "v_min"),
    )


class TrackingAC:
    """The unverified AC: PD tracking of ``r(t) = amplitude sin(omega t + phase)`` plus noise.

    Parameters
    ----------
    plant
        The feedback-mode plant (the AC answers with open-loop commands ``[a, 0]``).
    seed
        Seeds the phase and the noise.
    amplitude, period, kp, kd, noise, a_limit
        Reference amplitude (beyond the rail by default) and period (s), PD gains,
        noise standard deviation, and the AC's own saturation of ``a``.
    dt
        The sampling period: the AC keeps its own clock, one tick per call.
    """

    def __init__(
        self, plant: FeedbackModePlant, seed: int, *, amplitude: float = 1.2, period: float = 8.0,
        kp: float = 6.0, kd: float = 2.0, noise: float = 0.3, a_limit: float = 1.0, dt: float = 0.1,
    ) -> None:
        self.plant = plant
        rng = np.random.default_rng(seed)
        self.phase = float(rng.uniform(0.0, 2.0 * math.pi))
        self._rng = rng
        self.amplitude, self.omega = amplitude, 2.0 * math.pi / period
        self.kp, self.kd, self.noise, self.a_limit, self.dt = kp, kd, noise, a_limit, dt
        self.calls = 0

    def reference(self, t: float) -> float:
        """The position the AC chases at time ``t``."""
        return self.amplitude * math.sin(self.omega * t + self.phase)

    def __call__(self, x: FloatArray) -> FloatArray:
        """The command ``[a, 0]`` at state ``x = (p, v)``."""
        r = self.reference(self.calls * self.dt)
        r_dot = self.amplitude * self.omega * math.cos(self.omega * self.calls * self.dt + self.phase)
        self.calls += 1
        a = self.kp * (r - x[0]) + self.kd * (r_dot - x[1]) + self.noise * float(self._rng.standard_normal())
        return self.plant.open_loop([float(np.clip(a, -self.a_limit, self.a_limit))])


@dataclass(frozen=True)
class Scene:
    """The shared parts: system, certificate, plant, checker and LBC."""

    system: ConstrainedLinearSystem
    certificate: LyapunovCertificate
    plant: FeedbackModePlant
    checker: LyapunovChecker
    lbc: EllipsoidLBC
    x0: FloatArray

    @classmethod
    def build(cls, dt: float = 0.1) -> Scene:
        """Synthesise the ellipsoid (about a second) and wire the BSA parts."""
        system = double_integrator(dt)
        cert = synthesize_lyapunov(system)
        checker = LyapunovChecker(system, cert)
        # The LBC's continuation brakes harder than K: a saturated deadbeat-like
        # gain that stops the cart within a few steps, then hands over to K in E.
        gain = np.array([[-6.0, -5.0]])
        lbc = EllipsoidLBC(checker.plant, cert, system.umax, gain=gain, horizon=60)
        return cls(system, cert, checker.plant, checker, lbc, np.zeros(2))

    def bsa(self, ac: Callable[[FloatArray], Any]) -> BlackBoxSimplex:
        """Black-Box Simplex with ``ac``, the ellipsoid LBC and the Lyapunov checker."""
        dm = DecisionModule(self.checker, CommandSequence([self.plant.engage]))
        return BlackBoxSimplex(self.plant, ac, self.lbc, dm)

    def classical(self, ac: Callable[[FloatArray], Any]) -> ClassicalSimplex:
        """Classical Simplex with ``ac`` and the same verified ``K`` and ellipsoid."""
        return ClassicalSimplex(self.plant, ac, self.certificate, self.system)


def run_ac_alone(scene: Scene, ac: Callable[[FloatArray], Any], steps: int) -> FloatArray:
    """The AC's closed loop without any runtime assurance: states ``(steps + 1, 2)``."""
    x = scene.x0.copy()
    states = [x]
    for _ in range(steps):
        x = scene.plant.A @ x + scene.plant.B @ np.asarray(ac(x))[:1]
        states.append(x)
    return np.array(states)


class _StepClock:
    """A ``progress`` callback that records the wall-clock time of every step."""

    def __init__(self) -> None:
        self.stamps = [time.perf_counter()]

    def __call__(self, i: int, record: object) -> None:
        self.stamps.append(time.perf_counter())

    def median_ms(self) -> float:
        return 1e3 * float(np.median(np.diff(self.stamps))) if len(self.stamps) > 1 else math.nan


def _violations(system: ConstrainedLinearSystem, states: FloatArray) -> int:
    margins = system.h[None, :] - states @ system.H.T
    return int(np.sum(np.any(margins < 0.0, axis=1)))


@dataclass(frozen=True)
class ComparisonRow:
    """One seed: violations, AC fraction and time per step of each architecture.

    The times are the median wall-clock milliseconds of one whole step (controller,
    check, kernel re-check, plant); violations count the steps whose state is
    inadmissible.
    """

    seed: int
    ac_alone_violations: int
    classical_violations: int
    bsa_violations: int
    classical_ac_fraction: float
    bsa_ac_fraction: float
    classical_step_ms: float
    bsa_step_ms: float


def compare(
    seeds: Sequence[int], steps: int, scene: Scene | None = None,
    progress: Callable[[int, int, ComparisonRow], None] | None = None,
) -> tuple[list[ComparisonRow], dict[int, dict[str, Any]]]:
    """Run the AC alone, classical Simplex and BSA for every seed.

    Returns
    -------
    rows, runs
        One :class:`ComparisonRow` per seed, and per seed the states of the three
        runs (``"ac"``, ``"classical"``, ``"bsa"``) and the two traces.
    """
    scene = scene or Scene.build()
    rows: list[ComparisonRow] = []
    runs: dict[int, dict[str, Any]] = {}
    for k, seed in enumerate(seeds):
        alone = run_ac_alone(scene, TrackingAC(scene.plant, seed), steps)
        c_clock, b_clock = _StepClock(), _StepClock()
        ct = scene.classical(TrackingAC(scene.plant, seed)).run(scene.x0, steps, progress=c_clock)
        bt = scene.bsa(TrackingAC(scene.plant, seed)).run(scene.x0, steps, progress=b_clock)
        c_ms, b_ms = c_clock.median_ms(), b_clock.median_ms()
        row = ComparisonRow(
            seed, _violations(scene.system, alone), _violations(scene.system, ct.states),
            _violations(scene.system, bt.states), ct.transparency, bt.transparency, c_ms, b_ms,
        )
        rows.append(row)
        runs[seed] = {"ac": alone, "classical": ct, "bsa": bt}
        if progress is not None:
            progress(k, len(seeds), row)
    return rows, runs


def format_table(rows: Sequence[ComparisonRow]) -> str:
    """A markdown table of the rows, with a mean row."""
    head = ("| seed | AC alone: violating steps | classical: violations | BSA: violations "
            "| classical: AC actuated | BSA: AC actuated | classical: median ms/step "
            "| BSA: median ms/step |")
    lines = [head, "|" + "---|" * 8]
    for r in rows:
        lines.append(
            f"| {r.seed} | {r.ac_alone_violations} | {r.classical_violations} | {r.bsa_violations} "
            f"| {100 * r.classical_ac_fraction:.1f}% | {100 * r.bsa_ac_fraction:.1f}% "
            f"| {r.classical_step_ms:.3f} | {r.bsa_step_ms:.3f} |"
        )
    if rows:
        def mean(f: Callable[[ComparisonRow], float]) -> float:
            return float(np.mean([f(r) for r in rows]))

        lines.append(
            f"| mean | {mean(lambda r: r.ac_alone_violations):.1f} | "
            f"{mean(lambda r: r.classical_violations):.1f} | {mean(lambda r: r.bsa_violations):.1f} "
            f"| {100 * mean(lambda r: r.classical_ac_fraction):.1f}% "
            f"| {100 * mean(lambda r: r.bsa_ac_fraction):.1f}% "
            f"| {mean(lambda r: r.classical_step_ms):.3f} | {mean(lambda r: r.bsa_step_ms):.3f} |"
        )
    return "\n".join(lines)


def _ellipse(cert: LyapunovCertificate, points: int = 200) -> FloatArray:
    """Boundary points of ``{x^T P x = level}`` (2-D)."""
    L = np.linalg.cholesky(np.asarray(cert.P) / cert.level)
    t = np.linspace(0.0, 2.0 * math.pi, points)
    circle = np.stack([np.cos(t), np.sin(t)])
    out: FloatArray = np.linalg.solve(L.T, circle).T
    return out


def plot_comparison(scene: Scene, run: dict[str, Any], path: str | Path, seed: int) -> Path:
    """Write a PNG: phase-plane trajectories of the AC alone, classical Simplex and BSA."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    sysm = scene.system
    ct: Trace = run["classical"]
    bt: Trace = run["bsa"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.8), constrained_layout=True)
    ell = _ellipse(scene.certificate)
    p_lim, v_lim = float(sysm.h[0]), float(sysm.h[2])
    for ax, trace, title, colour in (
        (axes[0], ct, "classical Simplex", "tab:blue"),
        (axes[1], bt, "Black-Box Simplex", "tab:green"),
    ):
        ax.add_patch(plt.Rectangle((-p_lim, -v_lim), 2 * p_lim, 2 * v_lim, fill=False, lw=2,
                                   ec="black", label="admissible box"))
        ax.fill(ell[:, 0], ell[:, 1], color="gold", alpha=0.35, label="invariant ellipsoid E")
        ax.plot(ell[:, 0], ell[:, 1], color="darkgoldenrod", lw=1.2)
        alone = run["ac"]
        ax.plot(alone[:, 0], alone[:, 1], color="tab:red", lw=1.0, alpha=0.6, ls="--", label="AC alone")
        s = trace.states
        adv = np.array([src == "advanced" for src in trace.sources])
        ax.plot(s[:, 0], s[:, 1], color=colour, lw=1.0, alpha=0.8)
        ax.scatter(s[1:][adv, 0], s[1:][adv, 1], s=9, color=colour, label="AC actuated", zorder=3)
        ax.scatter(s[1:][~adv, 0], s[1:][~adv, 1], s=14, marker="x", color="black",
                   label="baseline / stored sequence", zorder=3)
        ax.set_title(f"{title}\nAC actuated {100 * trace.transparency:.0f}% of {trace.steps} steps, "
                     f"min margin {trace.min_margin:.3g}")
        # The rail's units: metres and seconds.
        ax.set_xlabel("position p (m)")
        ax.set_ylabel("velocity v (m/s)")
        # Zoom on the box: the AC alone leaves it (its dashed path runs off the axes).
        ax.set_xlim(-1.6 * p_lim, 1.6 * p_lim)
        ax.set_ylim(-1.6 * v_lim, 1.6 * v_lim)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=5, fontsize=9)
    fig.suptitle(f"Double integrator, |p| <= {p_lim:g} m, |v| <= {v_lim:g} m/s, "
                 f"|a| <= {float(sysm.umax[0]):g} m/s^2, same tracking AC (seed {seed})")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
