"""Coefficient-level agreement with the AeroBench reference (aero, engine, atmosphere).

Tolerance: <= 1e-9 relative, where "relative" divides by max(|reference|, 1e-12) so
that exact zeros must also come out as (near) exact zeros.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bbverify.aircraft.f16 import _constants as k
from bbverify.aircraft.f16 import _model as m

RTOL = 1e-9


def assert_rel(
    actual: np.ndarray, expected: np.ndarray, what: str, rtol: float = RTOL
) -> None:
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape, what
    rel = np.abs(actual - expected) / np.maximum(np.abs(expected), 1e-12)
    worst = np.unravel_index(np.argmax(rel), rel.shape) if rel.size else ()
    assert rel.max(initial=0.0) <= rtol, (
        f"{what}: max relative error {rel.max():.3e} at {worst}: "
        f"{actual[worst]!r} vs {expected[worst]!r}"
    )


def _same_table(ours: np.ndarray, ref: np.ndarray) -> None:
    np.testing.assert_allclose(ours, ref, rtol=1e-13, atol=1e-15)


@pytest.fixture(scope="module")
def aero(shared_dir: Path) -> dict[str, np.ndarray]:
    with np.load(shared_dir / "reference" / "f16" / "aero.npz") as d:
        return {name: d[name] for name in d.files}


@pytest.fixture(scope="module")
def engine(shared_dir: Path) -> dict[str, np.ndarray]:
    with np.load(shared_dir / "reference" / "f16" / "engine.npz") as d:
        return {name: d[name] for name in d.files}


@pytest.fixture(scope="module")
def atmos(shared_dir: Path) -> dict[str, np.ndarray]:
    with np.load(shared_dir / "reference" / "f16" / "atmosphere.npz") as d:
        return {name: d[name] for name in d.files}


# ----------------------------------------------------------------------- aero
def test_morelli_coefficients_match_published_values(
    aero: dict[str, np.ndarray],
) -> None:
    for letter, ours in k.MORELLI_COEFFICIENTS.items():
        np.testing.assert_array_equal(
            np.array(ours), aero[f"morelli_coef_{letter}"], err_msg=letter
        )


def test_geometry(aero: dict[str, np.ndarray]) -> None:
    np.testing.assert_array_equal(
        aero["geometry"], [k.CBAR, k.B_SPAN, k.XCG, k.XCG_REF]
    )


def test_morelli_model(aero: dict[str, np.ndarray]) -> None:
    out = np.empty((2000, 6))
    buf = np.empty(6)
    for i in range(2000):
        m.morelli(
            aero["alpha_rad"][i], aero["beta_rad"][i], aero["el_rad"][i], aero["ail_rad"][i],
            aero["rdr_rad"][i], aero["p"][i], aero["q"][i], aero["r"][i],
            k.CBAR, k.B_SPAN, aero["vt"][i], k.XCG, k.XCG_REF, buf,
        )  # fmt: skip
        out[i] = buf
    for j, name in enumerate(["Cx", "Cy", "Cz", "Cl", "Cm", "Cn"]):
        assert_rel(out[:, j], aero["morelli"][:, j], f"Morelli {name}")


@pytest.mark.parametrize(
    ("name", "func", "args"),
    [
        ("cx", m.stevens_cx, ("alpha_deg", "el_deg")),
        ("cy", m.stevens_cy, ("beta_deg", "ail_deg", "rdr_deg")),
        ("cz", m.stevens_cz, ("alpha_deg", "beta_deg", "el_deg")),
        ("cl", m.stevens_cl, ("alpha_deg", "beta_deg")),
        ("cm", m.stevens_cm, ("alpha_deg", "el_deg")),
        ("cn", m.stevens_cn, ("alpha_deg", "beta_deg")),
        ("dlda", m.stevens_dlda, ("alpha_deg", "beta_deg")),
        ("dldr", m.stevens_dldr, ("alpha_deg", "beta_deg")),
        ("dnda", m.stevens_dnda, ("alpha_deg", "beta_deg")),
        ("dndr", m.stevens_dndr, ("alpha_deg", "beta_deg")),
    ],
)
def test_stevens_tables_random_points(
    aero: dict[str, np.ndarray], name: str, func, args
) -> None:
    cols = [aero[a] for a in args]
    got = np.array([func(*(float(c[i]) for c in cols)) for i in range(2000)])
    assert_rel(got, aero[f"stevens_{name}"], f"stevens {name}")


def test_stevens_dampp(aero: dict[str, np.ndarray]) -> None:
    out = np.empty((2000, 9))
    for i in range(2000):
        m.stevens_dampp(float(aero["alpha_deg"][i]), out[i])
    assert_rel(out, aero["stevens_dampp"], "dampp")


def test_table_breakpoints_are_the_published_tables(
    aero: dict[str, np.ndarray],
) -> None:
    """Our typed-in tables equal the reference's lookups evaluated on the breakpoints
    (those evaluations carry a few ulps of interpolation rounding, hence 1e-13)."""
    np.testing.assert_array_equal(aero["alpha_nodes_deg"], np.arange(-10.0, 46.0, 5.0))
    _same_table(k.CX_TABLE, aero["cx_nodes"])
    _same_table(k.CM_TABLE, aero["cm_nodes"])
    _same_table(k.CZ_TABLE, aero["cz_nodes"])
    _same_table(k.CL_TABLE, aero["cl_nodes"])
    _same_table(k.CN_TABLE, aero["cn_nodes"])
    for name in ("dlda", "dldr", "dnda", "dndr"):
        _same_table(getattr(k, f"{name.upper()}_TABLE"), aero[f"{name}_nodes"])
    _same_table(k.DAMPP_TABLE, aero["dampp_nodes"])


def test_stevens_lookup_reproduces_its_breakpoints(aero: dict[str, np.ndarray]) -> None:
    """Evaluating our lookups on the breakpoints gives the node tables (the interpolation
    is exact at nodes, including the |beta| symmetry of cl and cn)."""
    for i, a in enumerate(aero["alpha_nodes_deg"]):
        for j, e in enumerate(aero["el_nodes_deg"]):
            assert m.stevens_cx(a, e) == pytest.approx(
                aero["cx_nodes"][i, j], abs=1e-15
            )
            assert m.stevens_cm(a, e) == pytest.approx(
                aero["cm_nodes"][i, j], abs=1e-15
            )
        for j, b in enumerate(aero["beta_abs_nodes_deg"]):
            if b > 0:
                assert m.stevens_cl(a, b) == pytest.approx(
                    aero["cl_nodes"][i, j], abs=1e-15
                )
                assert m.stevens_cl(a, -b) == pytest.approx(
                    -aero["cl_nodes"][i, j], abs=1e-15
                )
        for j, b in enumerate(aero["beta_nodes_deg"]):
            assert m.stevens_dnda(a, b) == pytest.approx(
                aero["dnda_nodes"][i, j], abs=1e-15
            )


def test_stevens_extrapolates_linearly_beyond_alpha_range() -> None:
    """Outside the breakpoints the lookup continues the end interval (no clamping)."""
    c40, c45 = m.stevens_cx(40.0, 0.0), m.stevens_cx(45.0, 0.0)
    assert m.stevens_cx(50.0, 0.0) == pytest.approx(c45 + (c45 - c40), rel=1e-12)
    cm10, cm5 = m.stevens_cm(-10.0, 0.0), m.stevens_cm(-5.0, 0.0)
    assert m.stevens_cm(-15.0, 0.0) == pytest.approx(cm10 + (cm10 - cm5), rel=1e-12)


# --------------------------------------------------------------------- engine
def test_thrust_grid(engine: dict[str, np.ndarray]) -> None:
    pw, alt, mach = (
        engine["thrust_grid_power"],
        engine["thrust_grid_alt"],
        engine["thrust_grid_mach"],
    )
    got = np.empty(engine["thrust_grid"].shape)
    for i, p in enumerate(pw):
        for j, h in enumerate(alt):
            for l_, mm in enumerate(mach):
                got[i, j, l_] = m.thrust(p, h, mm)
    assert_rel(got, engine["thrust_grid"], "thrust grid")


def test_thrust_random(engine: dict[str, np.ndarray]) -> None:
    got = np.array(
        [
            m.thrust(p, h, mm)
            for p, h, mm in zip(
                engine["thrust_rand_power"],
                engine["thrust_rand_alt"],
                engine["thrust_rand_mach"],
            )
        ]
    )
    assert_rel(got, engine["thrust_rand"], "thrust random")


def test_thrust_nodes_are_the_published_tables(engine: dict[str, np.ndarray]) -> None:
    _same_table(k.THRUST_IDLE, engine["thrust_idle_nodes"])
    _same_table(k.THRUST_MIL, engine["thrust_mil_nodes"])
    _same_table(k.THRUST_MAX, engine["thrust_max_nodes"])


def test_tgear_rtau_pdot(engine: dict[str, np.ndarray]) -> None:
    assert_rel(
        np.array([m.tgear(t) for t in engine["tgear_throttle"]]),
        engine["tgear"],
        "tgear",
    )
    assert_rel(np.array([m.rtau(v) for v in engine["rtau_dp"]]), engine["rtau"], "rtau")
    got = np.array(
        [[m.pdot(p3, p1) for p1 in engine["pdot_cpow"]] for p3 in engine["pdot_power"]]
    )
    assert_rel(got, engine["pdot"], "pdot")


# ----------------------------------------------------------------- atmosphere
def test_air_data_grid_and_random(atmos: dict[str, np.ndarray]) -> None:
    mach = np.empty(atmos["mach_grid"].shape)
    qbar = np.empty(atmos["qbar_grid"].shape)
    for i, v in enumerate(atmos["vt_grid"]):
        for j, h in enumerate(atmos["alt_grid"]):
            mach[i, j], qbar[i, j] = m.adc(v, h)
    assert_rel(mach, atmos["mach_grid"], "mach grid")
    assert_rel(qbar, atmos["qbar_grid"], "qbar grid")
    pairs = np.array([m.adc(v, h) for v, h in zip(atmos["vt_rand"], atmos["alt_rand"])])
    assert_rel(pairs[:, 0], atmos["mach_rand"], "mach random")
    assert_rel(pairs[:, 1], atmos["qbar_rand"], "qbar random")
