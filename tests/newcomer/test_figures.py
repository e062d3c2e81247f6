"""Figures explain themselves: legends, labelled axes, the certificate in use, a zoom
that never zooms out, output names that carry the variant, a formatted run table."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

pytest.importorskip("matplotlib")
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


@pytest.fixture(scope="module")
def runs():
    from bbverify.robots import paper_stress_scenario, run_scenario

    return {c: run_scenario(paper_stress_scenario(n_agents=3, steps=3, certificate=c))
            for c in ("exact", "paper")}


def _dotted(fig) -> int:
    return sum(1 for ax in fig.axes for line in ax.get_lines() if line.get_linestyle() == ":")


def test_snapshots_have_a_legend_units_and_rays_only_for_the_paper_certificate(runs):
    from bbverify.robots.plots import COLORS, plot_snapshots

    exact = plot_snapshots(runs["exact"], steps=[0, 2])
    paper = plot_snapshots(runs["paper"], steps=[0, 2])
    try:
        for fig in (exact, paper):
            labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
            assert any("rejected" in t for t in labels)
            assert any("stored sequence" in t for t in labels)
            assert any("d_min/2" in t for t in labels)
            assert all(ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)" for ax in fig.axes)
        assert _dotted(exact) == 0
        assert _dotted(paper) > 0
        assert "paper's terminal rays" in [t.get_text() for leg in paper.legends for t in leg.get_texts()]
    finally:
        plt.close("all")
    # Rejected proposals have a colour of their own.
    assert len(set(COLORS[k] for k in ("ac", "accepted", "stored", "rejected", "velocity"))) == 5


def test_trajectories_and_gif_are_written(runs, tmp_path):
    from bbverify.robots.plots import save_figures

    paths = save_figures(runs["exact"], tmp_path, stem="s")
    assert [p.name for p in paths] == ["s_trajectories.png", "s_snapshots.png", "s.gif"]
    assert all(p.stat().st_size > 0 for p in paths)


def test_run_table_is_formatted_text(runs):
    table = runs["exact"].table()
    assert isinstance(table, str)
    lines = table.splitlines()
    assert lines[0].split() == ["agents", "3"]
    assert any(line.strip().startswith("minimum separation") for line in lines)
    # Aligned: every value starts in the same column.
    rows = runs["exact"].rows()
    width = max(len(k) for k, _ in rows)
    assert all(line[2 + width:2 + width + 2] == "  " for line in lines)


def test_withheld_controllers_are_not_faults_and_the_summary_says_why():
    from bbverify.robots import paper_recovery_scenario, run_scenario

    run = run_scenario(paper_recovery_scenario(steps=18))
    tr = run.trace
    assert tr.rejections
    assert tr.withheld_steps == tuple(range(tr.rejections[0] + 1, tr.steps))
    assert tr.fault_steps == ()
    assert "controller faults     0" in tr.summary()
    assert "controllers withheld" in tr.summary()
    assert not any("RuntimeError" in f for f in tr.faults)
    rows = dict(run.rows())
    assert rows["controllers withheld"].startswith(f"from k = {tr.rejections[0] + 2}")
    assert "not the goal here" in rows["targets reached"]


def _robot_args(**kw):
    base = {"agents": 7, "uncertainty": None, "certificate": "exact", "between_samples": False,
            "separation": None, "solver": None, "seed": 0}
    return argparse.Namespace(**{**base, **kw})


def test_output_names_carry_the_variant():
    from bbverify.aircraft.cli import output_stem as aircraft_stem
    from bbverify.robots.cli import output_stem

    names = {output_stem(_robot_args()), output_stem(_robot_args(certificate="paper")),
             output_stem(_robot_args(separation="samples")), output_stem(_robot_args(seed=3)),
             output_stem(_robot_args(uncertainty="sensor")),
             output_stem(_robot_args(certificate="paper", separation="continuous"))}
    assert len(names) == 6
    assert output_stem(_robot_args()) == "robots_7"
    # The default MPC (the QP under the default deadlines) leaves the name alone;
    # another solver is a variant.
    assert output_stem(_robot_args(solver="slsqp")) == "robots_7_slsqp"
    assert output_stem(_robot_args(no_deadlines=True)) == "robots_7"  # SLSQP is the offline default
    # --between-samples is the default (continuous) separation: the same files.
    assert output_stem(_robot_args(between_samples=True)) == "robots_7"
    air = {"aircraft": 3, "diameter": 90000.0, "safety": 1500.0, "original": False,
           "coc": "waypoint", "certificate": "default", "networks": None}
    stems = {aircraft_stem(argparse.Namespace(**{**air, **kw}))
             for kw in ({}, {"certificate": "paper"}, {"safety": 500.0}, {"original": True})}
    assert len(stems) == 4


def _fake_aircraft_run(gap: float, safety: float):
    from bbverify.aircraft.scenarios import CircleScenario
    from bbverify.aircraft.system import AircraftRun

    t = np.linspace(0.0, 20.0, 21)
    # Three aircraft: 0 and 1 on parallel tracks ``gap`` apart, 2 far away.
    north = np.stack([1000.0 * t, 1000.0 * t + 0 * t, -40000.0 + 0 * t], axis=1)
    east = np.stack([0 * t, gap + 0 * t, 40000.0 + 0 * t], axis=1)
    pos = np.stack([north, east], axis=2)
    return AircraftRun(CircleScenario(3, 90000.0), pos, t, np.zeros((21, 3)),
                       np.zeros((10, 3)), None, safety)


@pytest.mark.parametrize(("gap", "safety"), [(300.0, 1500.0), (20.0, math.nan), (60000.0, 1500.0)])
def test_aircraft_zoom_never_zooms_out_and_holds_the_pair(monkeypatch, tmp_path, gap, safety):
    from bbverify.aircraft import figures

    captured = []
    monkeypatch.setattr(plt, "close", lambda fig=None: captured.append(fig))
    run = _fake_aircraft_run(gap, safety)
    figures.plot_closest_approach(run, tmp_path / "a.png")
    fig = captured[-1]
    full, zoom = fig.axes[0], fig.axes[1]
    fx, fy = np.ptp(full.get_xlim()), np.ptp(full.get_ylim())
    zx, zy = np.ptp(zoom.get_xlim()), np.ptp(zoom.get_ylim())
    assert max(zx, zy) <= max(fx, fy) + 1e-6
    _, tmin, i, j = run.min_separation
    k = int(np.argmin(np.abs(run.times - tmin)))
    (x0, x1), (y0, y1) = zoom.get_xlim(), zoom.get_ylim()
    for a in (i, j):
        north, east = run.positions[k, a]
        assert x0 <= east <= x1
        assert y0 <= north <= y1
    assert len(zoom.get_xticks()) <= 6
    assert full.get_legend() is not None
    plt.close(fig)
