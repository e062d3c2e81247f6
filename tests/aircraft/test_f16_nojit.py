"""One implementation, testable without JIT: the same source under NUMBA_DISABLE_JIT=1.

A subprocess (numba reads the variable at import) evaluates derivatives, the
autopilot and a short RK4 rollout as plain Python; the results must equal the
compiled ones to rounding.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

import bbverify.aircraft.f16 as f16

PROJECT_ROOT = Path(__file__).resolve().parents[2]

SCRIPT = textwrap.dedent(
    """
    import sys
    import numpy as np
    import numba
    assert numba.config.DISABLE_JIT, "NUMBA_DISABLE_JIT was not honoured"
    import bbverify.aircraft.f16 as f16
    from bbverify.aircraft.f16 import _model
    assert not hasattr(_model.closed_loop_row, "signatures"), "kernel is still compiled"
    from bbverify.aircraft.f16 import _kernels
    # the threaded fleet kernel's source, run directly (prange is range here)
    x2 = np.load(sys.argv[5]); m2 = np.load(sys.argv[3])[:2].reshape(1, 2)
    p2 = np.load(sys.argv[4])[:2].reshape(1, 2, 4)
    st = np.empty((7, 2, 16)); pos = np.empty((7, 2, 2)); adm = np.empty((7, 2), dtype=bool)
    lim = f16.DEFAULT_LIMITS.as_array()
    done = _kernels.rk4_segments_parallel(x2, m2, p2, 6, 1.0 / 30.0, 0, 0, 1, lim, st, pos, adm, 2)
    assert done == 6
    x, u, modes, params, x0, out = sys.argv[1:7]
    x = np.load(x); u = np.load(u); modes = np.load(modes); params = np.load(params); x0 = np.load(x0)
    res = {
        "xd_m": f16.derivative(x, u, model="morelli"),
        "xd_s": f16.derivative(x, u, model="stevens"),
        "u": f16.autopilot(x, modes, params),
        "traj": f16.rollout(x0, modes[:2], params[:2], 0.2),
        "traj_threaded": f16.rollout(x0, modes[:2], params[:2], 0.2, parallel=True),
        "margins": f16.limit_margins(x),
        "traj_kernel": st,
    }
    np.savez(out, **res)
    """
)


def _inputs() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    x = np.zeros((6, 16))
    for i in range(6):
        x[i] = f16.initial_state(
            450.0 + 80.0 * i,
            2000.0 + 500.0 * i,
            rng.uniform(-3, 3),
            100.0 * i,
            -50.0 * i,
        )
    x[:, f16.ALPHA] += rng.uniform(-0.05, 0.3, 6)
    x[:, f16.BETA] = rng.uniform(-0.1, 0.1, 6)
    x[:, f16.PHI] = rng.uniform(-1.0, 1.0, 6)
    x[:, f16.P : f16.R + 1] = rng.uniform(-0.3, 0.3, (6, 3))
    x[:, f16.POW] = rng.uniform(0.0, 100.0, 6)
    x[:, f16.INT_NZ :] = rng.uniform(-0.2, 0.2, (6, 3))
    u = rng.uniform([-0.5, -0.5, -0.1, 0.0], [3.0, 0.5, 0.1, 0.9], (6, 4))
    modes = np.array(
        [
            f16.BANK_HOLD,
            f16.WAYPOINT,
            f16.STRAIGHT_LEVEL,
            f16.CIRCLE,
            f16.REF_SL,
            f16.REF_LEVEL,
        ]
    )
    params = np.array(
        [
            [np.radians(-54.0), 2500.0, 700.0, 0.0],
            [5000.0, -3000.0, 2600.0, 650.0],
            [3000.0, 600.0, 0.0, 0.0],
            [np.radians(34.0), 3500.0, 807.0, 0.0],
            [4000.0, 550.0, 0.0, 0.0],
            [4500.0, 700.0, 0.0, 0.0],
        ]
    )
    x0 = x[:2].copy()
    return x, u, modes, params, x0


def test_same_results_without_jit(tmp_path: Path) -> None:
    x, u, modes, params, x0 = _inputs()
    names = []
    for name, arr in zip(
        ("x", "u", "modes", "params", "x0"), (x, u, modes, params, x0)
    ):
        np.save(tmp_path / f"{name}.npy", arr)
        names.append(str(tmp_path / f"{name}.npy"))
    out = tmp_path / "out.npz"
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONPATH=str(PROJECT_ROOT))
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, *names, str(out)],
        env=env, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    with np.load(out) as py:
        np.testing.assert_allclose(
            py["xd_m"], f16.derivative(x, u, model="morelli"), rtol=1e-12, atol=1e-12
        )
        np.testing.assert_allclose(
            py["xd_s"], f16.derivative(x, u, model="stevens"), rtol=1e-12, atol=1e-12
        )
        np.testing.assert_allclose(
            py["u"], f16.autopilot(x, modes, params), rtol=1e-12, atol=1e-14
        )
        np.testing.assert_allclose(
            py["traj"],
            f16.rollout(x0, modes[:2], params[:2], 0.2),
            rtol=1e-11,
            atol=1e-9,
        )
        np.testing.assert_allclose(
            py["margins"], f16.limit_margins(x), rtol=1e-12, atol=1e-12
        )
        np.testing.assert_array_equal(py["traj_threaded"], py["traj"])
        compiled = f16.rollout(x0, modes[:2], params[:2], 0.2, parallel=True)
        np.testing.assert_allclose(py["traj_kernel"], compiled, rtol=1e-11, atol=1e-9)
