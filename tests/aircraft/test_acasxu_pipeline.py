"""The MDP, the training and the build on tiny grids; the shipped files' provenance."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbverify.aircraft.acasxu import (
    encounter_inputs,
    load_networks,
    shipped_network_dir,
)
from bbverify.aircraft.acasxu.build import BUILD_INFO_NAME, build_networks
from bbverify.aircraft.acasxu.mdp import (
    MDPConfig,
    ScoreTable,
    cost_table,
    solve_mdp,
    step_relative,
    transition_matrices,
)
from bbverify.aircraft.acasxu.report import (
    encounter_queries,
    format_agreements,
    random_queries,
    run_report,
)
from bbverify.aircraft.acasxu.train import (
    TrainConfig,
    _train_one,
    score_targets,
    train_networks,
    training_set,
)
from bbverify.errors import InvalidArgument

TINY = MDPConfig(
    ranges=(0.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0, 14000.0, 22000.0, 32000.0, 45000.0, 62000.0, 68000.0),
    n_theta=12,
    n_psi=12,
    own_speeds=(807.0,),
    intruder_speeds=(700.0, 900.0),
)
TINY_TRAIN = TrainConfig(hidden=(10, 10), epochs=2, batch_size=128, extra_samples=300)
MIRROR = np.array([0, 2, 1, 4, 3])  # WL <-> WR, SL <-> SR


@pytest.fixture(scope="module")
def tiny_table() -> ScoreTable:
    return solve_mdp(TINY)


def test_tiny_value_iteration_converges_and_is_a_fixed_point(tiny_table: ScoreTable) -> None:
    assert tiny_table.converged
    cfg = tiny_table.config
    for iv in range(2):
        mats = transition_matrices(cfg, 807.0, cfg.intruder_speeds[iv])
        cost = cost_table(cfg, 807.0, cfg.intruder_speeds[iv])
        q = tiny_table.q[0, iv].astype(np.float64)  # (prev, s, a)
        v = q.min(axis=2).T  # (s, prev)
        for prev in range(5):
            backup = cost[:, prev, :] + cfg.discount * (mats[prev] @ v)
            # Bellman residual of the returned table: tol / (1 - discount) plus float32 storage.
            bound = cfg.tol / (1 - cfg.discount) + 1e-6 * np.abs(q[prev]).max()
            assert np.abs(backup - q[prev]).max() < bound


def test_transition_rows_are_substochastic(tiny_table: ScoreTable) -> None:
    for m in transition_matrices(TINY, 807.0, 700.0):
        sums = np.asarray(m.sum(axis=1)).ravel()
        assert np.all(m.data >= 0)
        assert np.all(sums <= 1 + 1e-12)
        # Only states near the outer range can lose mass.
        r = np.repeat(np.asarray(TINY.ranges), TINY.n_theta * TINY.n_psi)
        assert np.all(np.abs(sums[r < 45000.0] - 1.0) < 1e-12)


@settings(max_examples=40)
@given(
    r=st.floats(0.0, 60000.0),
    theta=st.floats(-math.pi, math.pi, exclude_max=True),
    psi=st.floats(-math.pi, math.pi, exclude_max=True),
    v_own=st.floats(100.0, 1200.0),
    v_int=st.floats(0.0, 1200.0),
    w_own=st.sampled_from([0.0, 1.25, -2.0, 3.0, -4.0]),
    w_int=st.sampled_from([0.0, 1.5, -1.5]),
)
def test_relative_step_matches_absolute_motion(r, theta, psi, v_own, v_int, w_own, w_int) -> None:
    """The MDP's relative kinematics agree with flying both aircraft in the F-16 frame."""
    dt = 1.0
    wo, wi = math.radians(w_own), math.radians(w_int)
    # Ownship at the origin heading north (F-16 psi = 0, math heading pi/2).
    h_own = math.pi / 2
    h_int = h_own + psi
    xi, yi = r * math.cos(h_own + theta), r * math.sin(h_own + theta)

    def fly(x, y, h, v, w):
        if abs(w) < 1e-12:
            return x + v * dt * math.cos(h), y + v * dt * math.sin(h), h
        h2 = h + w * dt
        return x + v / w * (math.sin(h2) - math.sin(h)), y - v / w * (math.cos(h2) - math.cos(h)), h2

    xo2, yo2, ho2 = fly(0.0, 0.0, h_own, v_own, wo)
    xi2, yi2, hi2 = fly(xi, yi, h_int, v_int, wi)
    # Back to F-16 rows (pn, pe, psi, vt) with psi = pi/2 - math heading.
    expect = encounter_inputs(np.array([[yo2, xo2, math.pi / 2 - ho2, v_own]]), np.array([[yi2, xi2, math.pi / 2 - hi2, v_int]]))[0]
    r2, t2, p2 = step_relative(np.array([r]), np.array([theta]), np.array([psi]), v_own, v_int, wo, wi, dt)
    assert r2[0] == pytest.approx(expect[0], abs=1e-6)
    if expect[0] > 1e-3:
        assert abs(math.remainder(t2[0] - expect[1], 2 * math.pi)) < 1e-6
    assert abs(math.remainder(p2[0] - expect[2], 2 * math.pi)) < 1e-9


@settings(max_examples=40)
@given(
    i_r=st.integers(0, len(TINY.ranges) - 1),
    i_t=st.integers(0, TINY.n_theta - 1),
    i_p=st.integers(0, TINY.n_psi - 1),
    prev=st.integers(0, 4),
    iv=st.integers(0, 1),
)
def test_table_is_mirror_symmetric(tiny_table: ScoreTable, i_r, i_t, i_p, prev, iv) -> None:
    """Mirroring the encounter (theta, psi -> -theta, -psi) swaps left and right."""
    n_t, n_p = TINY.n_theta, TINY.n_psi
    s = (i_r * n_t + i_t) * n_p + i_p
    s_m = (i_r * n_t + (-i_t) % n_t) * n_p + (-i_p) % n_p
    q = tiny_table.q[0, iv, prev, s]
    q_m = tiny_table.q[0, iv, MIRROR[prev], s_m]
    np.testing.assert_allclose(q_m[MIRROR], q, rtol=1e-5, atol=1e-7)


def test_table_behaves_like_collision_avoidance(tiny_table: ScoreTable) -> None:
    # Head-on at 4000 ft, intruder dead ahead: alert. Intruder behind, flying away: COC.
    raw = np.array([[4000.0, 0.05, -math.pi, 807.0, 807.0], [40000.0, math.pi - 0.1, 0.1, 807.0, 700.0]])
    adv = tiny_table.advisories(raw, np.array([0, 0]))
    assert adv[0] != 0
    assert adv[1] == 0


def test_table_interpolation_is_exact_at_grid_points(tiny_table: ScoreTable) -> None:
    rng = np.random.default_rng(0)
    x = tiny_table.grid_inputs(0, 1)
    rows = rng.choice(x.shape[0], 200, replace=False)
    prev = rng.integers(0, 5, 200)
    got = tiny_table.scores(x[rows], prev)
    np.testing.assert_allclose(got, tiny_table.q[0, 1, prev, rows], rtol=1e-6, atol=1e-7)


@settings(max_examples=50)
@given(st.lists(st.floats(-5.0, 5.0, allow_nan=False), min_size=5, max_size=5).filter(lambda v: len(set(v)) == 5))
def test_score_targets_preserve_the_order(q) -> None:
    """Exactly increasing in real arithmetic; in floats non-decreasing, strict past rounding."""
    t = score_targets(np.array([q]), 1e-4)[0]
    for i in range(5):
        for j in range(5):
            if q[i] < q[j]:
                assert t[i] <= t[j]
                if q[j] - q[i] > 1e-9:
                    assert t[i] < t[j]


def test_training_is_deterministic_and_seeded(tiny_table: ScoreTable) -> None:
    raw, q = training_set(tiny_table, 3, TINY_TRAIN.max_range)
    a = _train_one((raw, q, TINY_TRAIN, 3))
    b = _train_one((raw, q, TINY_TRAIN, 3))
    assert a.network.same_as(b.network)
    c = _train_one((raw, q, replace(TINY_TRAIN, seed=7), 3))
    assert not a.network.same_as(c.network)
    assert a.network.layer_sizes == (5, 10, 10, 5)
    assert 0.0 <= a.train_agreement <= 1.0
    assert math.isfinite(a.final_loss)
    # The output range stores the target scale; the scores keep the table's order.
    assert a.network.output_range is not None
    assert a.network.output_range > 0


def test_train_networks_gives_one_network_per_previous_advisory(tiny_table: ScoreTable) -> None:
    res = train_networks(tiny_table, replace(TINY_TRAIN, epochs=1))
    assert len(res) == 5
    assert len({r.network.weights[0].tobytes() for r in res}) == 5


def test_build_bytes_do_not_depend_on_workers(tmp_path: Path) -> None:
    cfg = replace(TINY_TRAIN, epochs=1)
    one = build_networks(tmp_path / "one", mdp_config=TINY, train_config=cfg, workers=1)
    two = build_networks(tmp_path / "two", mdp_config=TINY, train_config=cfg, workers=2)
    names = sorted(p.name for p in (tmp_path / "one").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "two").iterdir())
    assert len(names) == 6
    for name in names:
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes(), name
    back = load_networks(tmp_path / "one")
    assert all(x.same_as(y) for x, y in zip(back.networks, one.networks.networks))
    assert len(one.files) == 5
    assert two.table.converged


def test_report_on_a_tiny_table(tiny_table: ScoreTable, tmp_path: Path) -> None:
    ours = load_networks()
    rows, pngs = run_report(
        ours, tiny_table, ours, tmp_path, queries=300, plot_points=16, plot_headings_deg=(180.0,), plot_previous=(2,)
    )
    assert len(rows) == 6
    # Our set compared with itself agrees everywhere: the comparison can tell.
    self_rows = [r for r in rows if r.name.startswith("ours vs real")]
    assert all(r.same_advisory == 1.0 for r in self_rows)
    assert all(0.0 <= r.same_advisory <= 1.0 and r.queries == 300 for r in rows)
    assert int(rows[0].confusion.sum()) == 300
    text = format_agreements(rows)
    assert "ours vs table (random)" in text
    assert "%" in text
    assert [p.name for p in pngs] == ["policy_prev2.png"]
    assert pngs[0].stat().st_size > 1000


def test_query_sets_are_valid_inputs() -> None:
    rng = np.random.default_rng(1)
    for f in (random_queries, encounter_queries):
        raw, prev = f(500, rng)
        assert raw.shape == (500, 5)
        assert prev.shape == (500,)
        assert np.all((raw[:, 0] >= 0) & (raw[:, 0] <= 60760.0))
        assert np.all((raw[:, 1:3] >= -math.pi) & (raw[:, 1:3] < math.pi))
        assert np.all((raw[:, 3:] >= 700.0) & (raw[:, 3:] <= 900.0))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"ranges": (10.0, 20.0)}, "ranges must increase strictly from 0"),
        ({"n_theta": 2}, "n_theta must be an int >= 4"),
        ({"discount": 1.0}, r"discount must be in \(0, 1\)"),
        ({"own_speeds": (900.0, 800.0)}, "own_speeds must be increasing"),
    ],
)
def test_mdp_config_rejects_bad_settings(kwargs, match) -> None:
    with pytest.raises(InvalidArgument, match=match):
        MDPConfig(**kwargs)


def test_train_config_rejects_bad_settings() -> None:
    with pytest.raises(InvalidArgument, match="hidden"):
        TrainConfig(hidden=())
    with pytest.raises(InvalidArgument, match="epochs"):
        TrainConfig(epochs=0)


def test_shipped_files_come_from_the_default_build_settings() -> None:
    """The shipped build_info.json records today's default configurations."""
    info = json.loads((shipped_network_dir() / BUILD_INFO_NAME).read_text())
    assert info["mdp_config"] == json.loads(json.dumps(asdict(MDPConfig())))
    assert info["train_config"] == json.loads(json.dumps(asdict(TrainConfig())))
    assert info["converged"] is True
    assert min(info["train_agreement"]) > 0.9


def test_cli_parsers_and_clear_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import argparse

    from bbverify.aircraft.acasxu import cli

    p = argparse.ArgumentParser()
    cli.add_report_arguments(p)
    args = p.parse_args(["--networks", str(tmp_path / "absent"), "--out", str(tmp_path / "o")])
    assert cli.run_report(args) == 2
    assert "is not a directory" in capsys.readouterr().err
    b = argparse.ArgumentParser()
    cli.add_build_arguments(b)
    args = b.parse_args(["--out", str(tmp_path / "b"), "--workers", "0"])
    assert cli.run_build(args) == 2
    assert "--workers must be in 1..64, got 0" in capsys.readouterr().err


@pytest.mark.slow
def test_build_reproduces_the_shipped_files(tmp_path: Path) -> None:
    """The full `bbverify acasxu build` (minutes) gives the shipped bytes."""
    from bbverify.aircraft.acasxu import cli

    assert cli.main(["build", "--out", str(tmp_path)]) == 0
    for name in sorted(p.name for p in shipped_network_dir().iterdir() if p.suffix in (".nnet", ".json")):
        assert (tmp_path / name).read_bytes() == (shipped_network_dir() / name).read_bytes(), name


@pytest.mark.slow
def test_report_command_with_the_real_networks(shared_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from bbverify.aircraft.acasxu import cli

    code = cli.main(["report", "--networks", str(shared_dir / "acasxu"), "--out", str(tmp_path), "--queries", "2000"])
    assert code == 0
    out = capsys.readouterr().out
    for row in ("ours vs table (random)", "real vs table (encounter)", "ours vs real (encounter)"):
        assert row in out
    assert sorted(p.name for p in tmp_path.glob("*.png")) == [f"policy_prev{k}.png" for k in range(5)]


def test_extra_training_samples_carry_interpolated_table_scores(tiny_table: ScoreTable) -> None:
    raw0, _ = training_set(tiny_table, 1, 62000.0)
    raw, q = training_set(tiny_table, 1, 62000.0, extra_samples=400, seed=3)
    extra = raw.shape[0] - raw0.shape[0]
    assert 0 < extra <= 400
    np.testing.assert_allclose(q[:extra], tiny_table.scores(raw[:extra], np.full(extra, 1)))
    np.testing.assert_array_equal(raw[extra:], raw0)
    assert np.all(raw[:, 0] <= 62000.0)
