"""Agreement figures and policy plots: networks vs the table, ours vs the real ones.

Used by ``bbverify acasxu report``. Two query sets:

- *random*: uniform rho in [0, 60760] ft, theta and psi in [-pi, pi), speeds uniform
  over the table's speed grid, previous advisory uniform in 0..4;
- *encounter*: geometries on a course to a closest approach: a miss distance uniform
  in [0, 4000] ft reached after a time uniform in [0, 60] s, at straight-line motion,
  with random headings; kept when rho <= 60760 ft. Previous advisory uniform.

The table's advisory of a query is the arg-min of its multilinear interpolation
(:meth:`ScoreTable.scores`). Our networks' training set also draws off-grid points from
these two distributions (with other seeds, see :mod:`.train`), so "ours vs table" is an
in-distribution figure, not a held-out one from a different distribution.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bbverify.aircraft.acasxu.advisory import ADVISORIES, RANGE_CUTOFF_FT, NetworkSet
from bbverify.aircraft.acasxu.mdp import ScoreTable
from bbverify.errors import InvalidArgument

__all__ = [
    "Agreement",
    "agreement",
    "encounter_queries",
    "format_agreements",
    "network_policy",
    "plane_queries",
    "plot_policies",
    "random_queries",
    "run_report",
    "table_policy",
]

Policy = Callable[[NDArray[np.float64], NDArray[np.int64]], NDArray[np.int64]]
_SHORT = ("COC", "WL", "WR", "SL", "SR")


def random_queries(
    m: int, rng: np.random.Generator, speeds: tuple[float, float] = (700.0, 900.0)
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """``m`` uniform raw queries (M, 5) and previous advisories (M,)."""
    raw = np.empty((m, 5))
    raw[:, 0] = rng.uniform(0.0, RANGE_CUTOFF_FT, m)
    raw[:, 1] = rng.uniform(-math.pi, math.pi, m)
    raw[:, 2] = rng.uniform(-math.pi, math.pi, m)
    raw[:, 3] = rng.uniform(*speeds, m)
    raw[:, 4] = rng.uniform(*speeds, m)
    return raw, rng.integers(0, 5, m)


def encounter_queries(
    m: int, rng: np.random.Generator, speeds: tuple[float, float] = (700.0, 900.0),
    max_miss_ft: float = 4000.0, max_time_s: float = 60.0,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """``m`` raw queries on courses to a near miss, and previous advisories.

    Notes
    -----
    In the ownship frame (ownship at the origin along +x): the intruder's heading psi
    is uniform, the relative velocity is ``vr = v_int (cos psi, sin psi) - (v_own, 0)``;
    the closest-approach point is at distance ``d`` perpendicular to ``vr`` (random
    side) and is reached after ``t``; the query is the position ``p_cpa - vr t``.
    Rows beyond the cut-off are redrawn.
    """
    out = np.empty((0, 5))
    while out.shape[0] < m:
        k = 2 * (m - out.shape[0]) + 16
        psi = rng.uniform(-math.pi, math.pi, k)
        vo = rng.uniform(*speeds, k)
        vi = rng.uniform(*speeds, k)
        vr = np.stack([vi * np.cos(psi) - vo, vi * np.sin(psi)], axis=1)
        speed = np.linalg.norm(vr, axis=1)
        ok = speed > 1.0
        normal = np.stack([-vr[:, 1], vr[:, 0]], axis=1) / np.where(ok, speed, 1.0)[:, None]
        d = rng.uniform(0.0, max_miss_ft, k) * rng.choice([-1.0, 1.0], k)
        t = rng.uniform(0.0, max_time_s, k)
        p = normal * d[:, None] - vr * t[:, None]
        rho = np.linalg.norm(p, axis=1)
        keep = ok & (rho <= RANGE_CUTOFF_FT)
        rows = np.stack([rho, np.arctan2(p[:, 1], p[:, 0]), psi, vo, vi], axis=1)[keep]
        rows[:, 1] = np.where(rows[:, 1] >= math.pi, rows[:, 1] - 2 * math.pi, rows[:, 1])
        rows[:, 2] = np.where(rows[:, 2] >= math.pi, rows[:, 2] - 2 * math.pi, rows[:, 2])
        out = np.concatenate([out, rows])
    return out[:m], rng.integers(0, 5, m)


@dataclass(frozen=True)
class Agreement:
    """Agreement of two policies on one query set."""

    name: str
    queries: int
    same_advisory: float  # fraction with identical advisories
    same_alerting: float  # fraction where both are COC or both are not
    per_prev: tuple[float, ...]  # same_advisory per previous advisory
    near: float  # same_advisory among queries with rho < 15000 ft
    confusion: NDArray[np.int64]  # (5, 5): rows = first policy, columns = second


def agreement(name: str, a: NDArray[np.int64], b: NDArray[np.int64], raw: NDArray[np.float64], prev: NDArray[np.int64]) -> Agreement:
    """Compare two advisory arrays on the same queries."""
    a = np.asarray(a)
    b = np.asarray(b)
    if a.shape != b.shape or a.shape != prev.shape:
        raise InvalidArgument(f"agreement: advisory arrays must share shape {prev.shape}, got {a.shape} and {b.shape}")
    same = a == b
    per = tuple(float(same[prev == k].mean()) if np.any(prev == k) else math.nan for k in range(5))
    near = raw[:, 0] < 15000.0
    conf = np.zeros((5, 5), dtype=np.int64)
    np.add.at(conf, (a, b), 1)
    return Agreement(
        name=name, queries=int(a.size), same_advisory=float(same.mean()),
        same_alerting=float(np.mean((a == 0) == (b == 0))), per_prev=per,
        near=float(same[near].mean()) if near.any() else math.nan, confusion=conf,
    )


def format_agreements(rows: list[Agreement]) -> str:
    """A plain-text table of agreement figures (percent)."""
    head = f"{'comparison':<44} {'N':>7} {'same adv':>9} {'alerting':>9} {'rho<15k':>8} " + " ".join(
        f"{'prev=' + s:>8}" for s in _SHORT
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r.name:<44} {r.queries:>7d} {100 * r.same_advisory:>8.2f}% {100 * r.same_alerting:>8.2f}% "
            f"{100 * r.near:>7.2f}% " + " ".join(f"{100 * v:>7.2f}%" for v in r.per_prev)
        )
    return "\n".join(lines)


def plane_queries(
    psi_rel: float, v_own: float, v_int: float, extent: tuple[float, float, float, float], n: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Raw queries on an n x n grid of intruder positions (x ahead, y left, ft)."""
    xs = np.linspace(extent[0], extent[1], n)
    ys = np.linspace(extent[2], extent[3], n)
    gx, gy = np.meshgrid(xs, ys)
    raw = np.empty((gx.size, 5))
    raw[:, 0] = np.hypot(gx, gy).ravel()
    raw[:, 1] = np.arctan2(gy, gx).ravel()
    raw[:, 2] = psi_rel
    raw[:, 3] = v_own
    raw[:, 4] = v_int
    return raw, xs, ys


def plot_policies(
    out_dir: Path,
    sources: dict[str, Policy],
    *,
    prefix: str = "policy",
    psi_deg: tuple[float, ...] = (-180.0, -90.0, 90.0),
    v_own: float = 807.0,
    v_int: float = 807.0,
    extent: tuple[float, float, float, float] = (-15000.0, 45000.0, -30000.0, 30000.0),
    n: int = 240,
    previous: tuple[int, ...] = (0, 1, 2, 3, 4),
) -> list[Path]:
    """One PNG per previous advisory: advisory over the relative plane.

    Parameters
    ----------
    out_dir : Path
    sources : dict of name -> policy(raw (M, 5), prev (M,)) -> advisories (M,)
        One row of panels per source (e.g. table, our networks, the real ones).
    psi_deg : tuple of float
        One column per intruder relative heading (deg, counterclockwise).
    v_own, v_int : float
        Speeds of the plotted encounters (ft/s).
    extent : (x_min, x_max, y_min, y_max)
        Plotted intruder positions (ft), x ahead of the ownship, y to its left.
    n : int
        Pixels per side of each panel.
    previous : tuple of int
        The previous advisories to plot (one file each).

    Returns
    -------
    list of Path
        The files written, ``{prefix}_prev{k}.png``.

    Notes
    -----
    The ownship sits at the origin flying along +x (drawn as a black triangle); each
    pixel is the advisory for an intruder at that position with the given relative
    heading (drawn as arrows) and speeds, as in the ACAS Xu policy plots of
    Julian et al.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    colors = ["#f0f0f0", "#9ecae1", "#fdae6b", "#08519c", "#a63603"]
    cmap = ListedColormap(colors)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for k in previous:
        fig, axes = plt.subplots(
            len(sources), len(psi_deg), figsize=(4.2 * len(psi_deg), 3.9 * len(sources)), squeeze=False
        )
        for r, (name, policy) in enumerate(sources.items()):
            for c, psi in enumerate(psi_deg):
                raw, xs, ys = plane_queries(math.radians(psi), v_own, v_int, extent, n)
                adv = policy(raw, np.full(raw.shape[0], k, dtype=np.int64)).reshape(n, n)
                ax = axes[r, c]
                ax.imshow(adv, origin="lower", extent=(xs[0] / 1e3, xs[-1] / 1e3, ys[0] / 1e3, ys[-1] / 1e3),
                          cmap=cmap, vmin=-0.5, vmax=4.5, interpolation="nearest")
                ax.plot([0], [0], marker=">", color="k", markersize=8)
                qx, qy = np.meshgrid(np.linspace(extent[0], extent[1], 6)[1:-1], np.linspace(extent[2], extent[3], 6)[1:-1])
                ax.quiver(qx / 1e3, qy / 1e3, np.cos(math.radians(psi)), np.sin(math.radians(psi)),
                          color="0.3", width=0.004, scale=18)
                ax.set_title(f"{name}: psi = {psi:g} deg", fontsize=9)
                ax.set_xlabel("ahead (kft)", fontsize=8)
                ax.set_ylabel("left (kft)", fontsize=8)
                ax.tick_params(labelsize=7)
        fig.suptitle(
            f"Advisory over the relative plane, previous advisory {ADVISORIES[k]}, "
            f"v_own = {v_own:g} ft/s, v_int = {v_int:g} ft/s", fontsize=10,
        )
        fig.legend(handles=[Patch(color=colors[i], label=_SHORT[i]) for i in range(5)],
                   loc="lower center", ncol=5, fontsize=8)
        fig.tight_layout(rect=(0, 0.04, 1, 0.96))
        path = out_dir / f"{prefix}_prev{k}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


def network_policy(networks: NetworkSet) -> Policy:
    """The advisory function of a network set (float32 reference semantics)."""
    def policy(raw: NDArray[np.float64], prev: NDArray[np.int64]) -> NDArray[np.int64]:
        return networks.advisories(raw, prev)
    return policy


def table_policy(table: ScoreTable) -> Policy:
    """The advisory function of a score table (multilinear interpolation)."""
    def policy(raw: NDArray[np.float64], prev: NDArray[np.int64]) -> NDArray[np.int64]:
        return table.advisories(raw, prev)
    return policy


def run_report(
    ours: NetworkSet, table: ScoreTable, real: NetworkSet | None, out_dir: Path,
    *, queries: int = 20000, seed: int = 0, plot_points: int = 240,
    plot_headings_deg: tuple[float, ...] = (-180.0, -90.0, 90.0),
    plot_previous: tuple[int, ...] = (0, 1, 2, 3, 4),
) -> tuple[list[Agreement], list[Path]]:
    """Compute the agreement figures and write the plots.

    Parameters
    ----------
    ours : NetworkSet
        Our networks (compared with the table).
    table : ScoreTable
        The value-iteration table they compress.
    real : NetworkSet or None
        The real ACAS Xu networks, compared with both when given.
    out_dir : Path
        Receives ``policy_prev{k}.png``.
    queries : int
        Queries per query set (random, encounter).
    seed : int
        Query sampling seed.
    plot_points : int
        Pixels per side of each policy panel.
    plot_headings_deg : tuple of float
        Intruder relative headings of the panel columns.
    plot_previous : tuple of int
        Previous advisories to plot (default: all five).

    Returns
    -------
    (agreements, png_paths)

    Raises
    ------
    InvalidArgument
        ``queries`` < 1.
    """
    if queries < 1:
        raise InvalidArgument(f"run_report: queries must be positive, got {queries}")
    rng = np.random.default_rng(seed)
    speeds = (float(min(table.config.own_speeds + table.config.intruder_speeds)),
              float(max(table.config.own_speeds + table.config.intruder_speeds)))
    sets = {"random": random_queries(queries, rng, speeds), "encounter": encounter_queries(queries, rng, speeds)}
    rows = []
    for qname, (raw, prev) in sets.items():
        t_adv = table.advisories(raw, prev)
        o_adv = ours.advisories(raw, prev)
        rows.append(agreement(f"ours vs table ({qname})", o_adv, t_adv, raw, prev))
        if real is not None:
            r_adv = real.advisories(raw, prev)
            rows.append(agreement(f"real vs table ({qname})", r_adv, t_adv, raw, prev))
            rows.append(agreement(f"ours vs real ({qname})", o_adv, r_adv, raw, prev))
    sources: dict[str, Any] = {"table": table_policy(table), "ours": network_policy(ours)}
    if real is not None:
        sources["real ACAS Xu"] = network_policy(real)
    pngs = plot_policies(out_dir, sources, n=plot_points, psi_deg=plot_headings_deg, previous=plot_previous)
    return rows, pngs
