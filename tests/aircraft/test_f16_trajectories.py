"""Closed-loop trajectories against trajectories.npz and scenarios.npz.

The fixed-step RK4 (dt = 1/30 s) is compared with the reference's tight integrator
(``*_tight_`` runs, DOP853 at 1e-10). ACAS Xu runs are replayed from their
recorded advisories (``decision_cmd``) through the bank-hold autopilot, so no
network is needed: after a decision flips between integrators (enc2 at t = 10 s)
each replay is compared with its own run, and the advisory sequences themselves
are compared, never positions across a flip.

Measured worst horizontal position errors over 60 s (RK4, dt = 1/30 s):
trim 1e-6 ft, sl 3e-7 ft, wp 4.9 ft (65 deg bank-limited turns), enc1 0.017 ft,
enc2 0.022 ft. The ``integrator="rk45"`` option reproduces the reference's own
default RK45 runs to ~1e-8 ft.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import bbverify.aircraft.f16 as f16

WAYPOINTS = f16.WP_EXAMPLE_WAYPOINTS
acas_replay = f16.acas_replay


@pytest.fixture(scope="module")
def traj(shared_dir: Path) -> dict[str, np.ndarray]:
    with np.load(shared_dir / "reference" / "f16" / "trajectories.npz") as d:
        return {name: d[name] for name in d.files}


@pytest.fixture(scope="module")
def scen(shared_dir: Path) -> dict[str, np.ndarray]:
    with np.load(shared_dir / "reference" / "f16" / "scenarios.npz") as d:
        return {name: d[name] for name in d.files}


def fleet_ref(x: np.ndarray) -> np.ndarray:
    return x.reshape(x.shape[0], -1, 16)


def horizontal_error(ours: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return np.hypot(
        ours[..., f16.PN] - ref[..., f16.PN], ours[..., f16.PE] - ref[..., f16.PE]
    )


def test_trim_run(traj: dict[str, np.ndarray]) -> None:
    x0 = traj["trim_tight_x"][0]
    states = f16.rollout(x0, [f16.CONSTANT], [[0.0, 0.0, 0.0, 0.0]], 60.0)
    ref = fleet_ref(traj["trim_tight_x"])
    assert horizontal_error(states, ref).max() < 1e-3
    assert np.abs(states[..., f16.H] - ref[..., f16.H]).max() < 1e-3
    # the documented drift of the Morelli/trim mismatch
    assert states[-1, 0, f16.H] == pytest.approx(1100.0, abs=5.0)
    assert states[-1, 0, f16.VT] == pytest.approx(520.6, abs=0.2)


def test_straight_and_level_run(traj: dict[str, np.ndarray]) -> None:
    x0 = traj["sl_tight_x"][0]
    states = f16.rollout(x0, [f16.REF_SL], [[3600.0, 550.0, 0.0, 0.0]], 60.0)
    ref = fleet_ref(traj["sl_tight_x"])
    assert horizontal_error(states, ref).max() < 1e-3
    assert np.abs(states - ref).max(axis=(0, 1))[f16.H] < 1e-3


def test_waypoint_run(traj: dict[str, np.ndarray]) -> None:
    x0 = traj["wp_tight_x"][0]
    r, index = f16.simulate_waypoint_sequence(x0, WAYPOINTS, 550.0, 60.0)
    ref = fleet_ref(traj["wp_tight_x"])
    ref_index = np.array([int(mode.split()[1]) - 1 for mode in traj["wp_tight_mode"]])
    np.testing.assert_array_equal(index, ref_index)
    err = horizontal_error(r.states, ref)
    # RK4 at 1/30 s in the 65 deg bank-limited turns: 4.94 ft at 60 s (1/60 s: 0.34 ft)
    assert err.max() < 5.0
    assert np.abs(r.states[..., f16.H] - ref[..., f16.H]).max() < 1.0
    assert r.all_admissible


def test_waypoint_run_converges_with_smaller_step(traj: dict[str, np.ndarray]) -> None:
    """The wp error is RK4 truncation: halving the step divides it by ~2^4."""
    x0 = traj["wp_tight_x"][0]
    r, _ = f16.simulate_waypoint_sequence(x0, WAYPOINTS, 550.0, 60.0, dt=1.0 / 60.0)
    assert horizontal_error(r.states, fleet_ref(traj["wp_tight_x"])).max() < 0.5


@pytest.mark.parametrize("name", ["enc1", "enc2"])
def test_acas_encounter_replay_tight(traj: dict[str, np.ndarray], name: str) -> None:
    pre = f"{name}_tight"
    x0 = fleet_ref(traj[f"{pre}_x"])[0]
    modes, params = acas_replay(x0, traj[f"{pre}_decision_cmd"], 30)
    states = f16.rollout_segments(x0, modes, params, 2.0)
    ref = fleet_ref(traj[f"{pre}_x"])
    assert states.shape == ref.shape
    assert horizontal_error(states, ref).max() < 0.1
    sep = np.hypot(*(states[:, 0, 9:11] - states[:, 1, 9:11]).T)
    ref_sep = np.hypot(*(ref[:, 0, 9:11] - ref[:, 1, 9:11]).T)
    assert sep.min() == pytest.approx(ref_sep.min(), abs=0.1)


def test_enc2_advisory_sequences_differ_only_at_the_documented_flip(
    traj: dict[str, np.ndarray],
) -> None:
    """Compare advisory sequences across integrators, not positions after the flip."""
    default, tight = traj["enc2_decision_cmd"], traj["enc2_tight_decision_cmd"]
    diff = np.argwhere(default != tight)
    np.testing.assert_array_equal(diff, [[5, 0]])  # t = 10 s, aircraft 0: COC vs SL
    assert traj["enc2_decision_t"][5] == pytest.approx(10.0)


@pytest.mark.parametrize("name", ["enc1", "enc2", "sl"])
def test_rk45_option_reproduces_reference_default_runs(
    traj: dict[str, np.ndarray], name: str
) -> None:
    x0 = fleet_ref(traj[f"{name}_x"])[0]
    if name == "sl":
        modes = np.full((30, 1), f16.REF_SL)
        params = np.tile([3600.0, 550.0, 0.0, 0.0], (30, 1, 1))
    else:
        modes, params = acas_replay(x0, traj[f"{name}_decision_cmd"], 30)
    r = f16.simulate_segments(x0, modes, params, 2.0, integrator="rk45")
    assert r.completed
    ref = fleet_ref(traj[f"{name}_x"])
    assert horizontal_error(r.states, ref).max() < 1e-5


def test_autopilot_matches_recorded_commands(traj: dict[str, np.ndarray]) -> None:
    """The pure-function autopilot gives the reference's u_ref on the reference's states."""
    pre = "enc1_tight"
    x = fleet_ref(traj[f"{pre}_x"])
    u_ref = traj[f"{pre}_u_ref"].reshape(x.shape[0], -1, 4)
    modes, params = acas_replay(x[0], traj[f"{pre}_decision_cmd"], 31)
    for kk in range(x.shape[0]):
        # at sample k >= 1 the recorded u_ref uses the mode in force before the decision
        seg = 0 if kk == 0 else (kk - 1) // 60
        u = f16.autopilot(x[kk], modes[seg], params[seg])
        np.testing.assert_allclose(u, u_ref[kk], rtol=1e-9, atol=1e-12)
    xs = fleet_ref(traj["sl_tight_x"])[:, 0]
    u = f16.autopilot(
        xs,
        np.full(xs.shape[0], f16.REF_SL),
        np.tile([3600.0, 550.0, 0.0, 0.0], (xs.shape[0], 1)),
    )
    np.testing.assert_allclose(u, traj["sl_tight_u_ref"], rtol=1e-9, atol=1e-12)


def _scenario_replay(
    scen: dict[str, np.ndarray], name: str, integrator: str
) -> tuple[np.ndarray, np.ndarray]:
    x0 = scen[f"{name}_init"]
    cmd = scen[f"{name}_decision_cmd"]
    modes, params = acas_replay(x0, cmd, 50)
    # the waypoint altitude is the start altitude in these scenarios
    np.testing.assert_array_equal(scen[f"{name}_waypoints"][:, 2], x0[:, f16.H])
    r = f16.simulate_segments(x0, modes, params, 2.0, integrator=integrator)
    assert r.completed
    return np.asarray(r.states), np.asarray(r.positions)


def test_three_aircraft_circle_replay(scen: dict[str, np.ndarray]) -> None:
    states, _ = _scenario_replay(scen, "n3", "rk4")
    err = np.hypot(
        states[:, :, f16.PN] - scen["n3_pos_n"], states[:, :, f16.PE] - scen["n3_pos_e"]
    )
    # the reference ran default RK45 here (measured difference 0.47 ft over 100 s)
    assert err.max() < 2.0
    sep01 = np.hypot(*(states[:, 0, 9:11] - states[:, 1, 9:11]).T)
    assert sep01.min() == pytest.approx(float(scen["n3_pair_min_sep"][0, 1]), abs=0.1)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["n4", "n7", "n15"])
def test_circle_scenarios_replay_rk45(scen: dict[str, np.ndarray], name: str) -> None:
    states, _ = _scenario_replay(scen, name, "rk45")
    err = np.hypot(
        states[:, :, f16.PN] - scen[f"{name}_pos_n"],
        states[:, :, f16.PE] - scen[f"{name}_pos_e"],
    )
    assert (
        err.max() < 0.05
    )  # float32 storage of ~5e4 ft positions (measured <= 0.004 ft)
    n = states.shape[1]
    ours = min(
        np.hypot(*(states[:, i, 9:11] - states[:, j, 9:11]).T).min()
        for i in range(n)
        for j in range(i + 1, n)
    )
    ref = scen[f"{name}_pair_min_sep"][np.triu_indices(n, 1)].min()
    assert ours == pytest.approx(float(ref), abs=1e-3)
