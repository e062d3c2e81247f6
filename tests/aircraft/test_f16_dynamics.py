"""Full closed-loop derivatives against dynamics.npz (both models, all 2000 rows).

Tolerance: 1e-8 relative per entry, the denominator being max(|reference|, 1e-9 *
the column's largest magnitude), so that entries which are zero up to rounding in
the reference (e.g. beta_dot near wings-level trim) are compared at the scale of
their column instead of dividing rounding noise by ~0. The measured worst case is
~2e-12.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import bbverify.aircraft.f16 as f16
from bbverify.aircraft.f16 import _constants as k

RTOL = 1e-8


def assert_rel_cols(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    actual = np.atleast_2d(np.asarray(actual, dtype=float).T).T
    expected = np.atleast_2d(np.asarray(expected, dtype=float).T).T
    assert actual.shape == expected.shape, what
    floor = 1e-9 * np.max(np.abs(expected), axis=0, keepdims=True)
    rel = np.abs(actual - expected) / np.maximum(
        np.abs(expected), np.maximum(floor, 1e-300)
    )
    assert np.isfinite(actual).all(), what
    worst = np.unravel_index(np.argmax(rel), rel.shape)
    assert rel.max() <= RTOL, f"{what}: max relative error {rel.max():.3e} at {worst}"


@pytest.fixture(scope="module")
def dyn(shared_dir: Path) -> dict[str, np.ndarray]:
    with np.load(shared_dir / "reference" / "f16" / "dynamics.npz") as d:
        return {name: d[name] for name in d.files}


@pytest.mark.parametrize("model", ["morelli", "stevens"])
def test_closed_loop_derivative_all_rows(
    dyn: dict[str, np.ndarray], model: str
) -> None:
    xd = f16.derivative(dyn["x"], dyn["u_ref"], model=model)
    assert xd.shape == (2000, 16)
    assert_rel_cols(xd, dyn[f"xd_{model}"], f"xd {model}")


@pytest.mark.parametrize("model", ["morelli", "stevens"])
def test_closed_loop_outputs(dyn: dict[str, np.ndarray], model: str) -> None:
    out = f16.derivative_outputs(dyn["x"], dyn["u_ref"], model=model)
    assert_rel_cols(out.nz, dyn[f"Nz_{model}"], "Nz")
    assert_rel_cols(out.ps, dyn[f"ps_{model}"], "ps")
    assert_rel_cols(out.ny_r, dyn[f"Ny_r_{model}"], "Ny_r")
    assert_rel_cols(out.u_out, dyn[f"u_out_{model}"], "u_out")
    # surfaces in degrees, as in the reference's u_deg
    np.testing.assert_allclose(out.u_out[:, 0], dyn["u_deg"][:, 0], rtol=1e-12)
    np.testing.assert_allclose(
        np.degrees(out.u_out[:, 1:4]), dyn["u_deg"][:, 1:], rtol=1e-9, atol=1e-12
    )
    assert not out.xd.flags.writeable


@pytest.mark.parametrize("model", ["morelli", "stevens"])
def test_open_loop_plant(dyn: dict[str, np.ndarray], model: str) -> None:
    xd, nz_ny_az_ay = f16.plant_derivative(
        dyn["x"][:, :13], dyn["plant_u_deg"], model=model
    )
    assert_rel_cols(xd, dyn[f"plant_xd_{model}"], f"plant xd {model}")
    assert_rel_cols(nz_ny_az_ay, dyn[f"plant_Nz_Ny_az_ay_{model}"], "Nz Ny az ay")


@pytest.mark.parametrize("model", ["morelli", "stevens"])
def test_trim_point(dyn: dict[str, np.ndarray], model: str) -> None:
    x = np.zeros(16)
    x[:13] = f16.XEQUIL
    xd = f16.derivative(x, np.zeros(4), model=model)
    assert_rel_cols(xd[None], dyn[f"trim_closed_xd_{model}"][None], "trim closed")
    pxd, out = f16.plant_derivative(
        x[None, :13], np.asarray(f16.UEQUIL)[None], model=model
    )
    np.testing.assert_allclose(
        pxd[0], dyn[f"trim_plant_xd_{model}"], rtol=1e-9, atol=1e-12
    )
    np.testing.assert_allclose(
        out[0, :2], dyn[f"trim_plant_Nz_Ny_{model}"], rtol=1e-9, atol=1e-12
    )


def test_trim_is_stevens_equilibrium_not_morelli(dyn: dict[str, np.ndarray]) -> None:
    """The documented quirk: the trim point only balances the Stevens tables."""
    x = np.zeros(16)
    x[:13] = f16.XEQUIL
    stevens = f16.derivative(x, np.zeros(4), model="stevens")
    morelli = f16.derivative(x, np.zeros(4), model="morelli")
    assert np.abs(stevens[[f16.VT, f16.ALPHA, f16.Q]]).max() < 1e-3
    assert morelli[f16.VT] == pytest.approx(0.33, abs=0.01)
    assert morelli[f16.Q] == pytest.approx(-0.187, abs=0.002)


def test_published_constants(dyn: dict[str, np.ndarray]) -> None:
    np.testing.assert_array_equal(f16.XEQUIL, dyn["xequil"])
    np.testing.assert_array_equal(f16.UEQUIL, dyn["uequil"])
    np.testing.assert_array_equal(k.K_LONG, dyn["K_long"])
    np.testing.assert_array_equal(k.K_LAT, dyn["K_lat"])
    np.testing.assert_array_equal(k.K_LQR, dyn["K_lqr"])
    limits = [k.THROTTLE_MIN, k.THROTTLE_MAX, -k.ELEVATOR_MAX_DEG, k.ELEVATOR_MAX_DEG,
              -k.AILERON_MAX_DEG, k.AILERON_MAX_DEG, -k.RUDDER_MAX_DEG, k.RUDDER_MAX_DEG,
              k.NZ_MIN, k.NZ_MAX]  # fmt: skip
    np.testing.assert_array_equal(limits, dyn["ctrl_limits"])
    consts = [k.S_WING, k.B_SPAN, k.CBAR, k.RMASS, k.XCG_REF, k.XCG, k.HENG, k.C1, k.C2,
              k.C3, k.C4, k.C5, k.C6, k.C7, k.C8, k.C9, k.RTOD, k.G0, k.XA_PILOT]  # fmt: skip
    np.testing.assert_array_equal(consts, dyn["plant_constants"])


def test_corrections_change_only_what_they_claim(dyn: dict[str, np.ndarray]) -> None:
    """The optional fixes are off by default, and each changes the derivative."""
    x, u = dyn["x"][1000:1100], dyn["u_ref"][1000:1100]
    base = f16.derivative(x, u)
    fixed_damp = f16.derivative(x, u, fix_double_damping=True)
    fixed_ps = f16.derivative(x, u, fix_ps_alpha=True)
    # double damping only enters the plant; the ps fix only the roll integrator
    assert np.abs(fixed_damp - base).max() > 1e-6
    np.testing.assert_array_equal(fixed_ps[:, :14], base[:, :14])
    np.testing.assert_array_equal(fixed_ps[:, 15], base[:, 15])
    assert np.abs(fixed_ps[:, 14] - base[:, 14]).max() > 1e-6
    # the Stevens model never had double damping: the switch is a no-op there
    np.testing.assert_array_equal(
        f16.derivative(x, u, model="stevens", fix_double_damping=True),
        f16.derivative(x, u, model="stevens"),
    )


def test_extrapolation_flag(dyn: dict[str, np.ndarray]) -> None:
    x = dyn["x"][:5].copy()
    x[:, f16.ALPHA] = np.radians(20.0)
    x[:, f16.BETA] = 0.0
    x[:, f16.H] = 10000.0
    x[:, f16.VT] = 600.0
    x[1, f16.ALPHA] = np.radians(50.0)
    x[2, f16.BETA] = np.radians(-31.0)
    x[3, f16.H] = 51000.0
    x[4, f16.VT] = 1200.0  # Mach > 1 at 10000 ft
    flags = f16.derivative_outputs(x, np.zeros(4)).extrapolated
    np.testing.assert_array_equal(flags, [False, True, True, True, True])
