"""Classical Simplex's Lyapunov machinery, for comparison with Black-Box Simplex.

For a linear plant ``x+ = A x + B v`` with admissible states ``H x <= h`` and input
bounds ``|v| <= umax`` (a :class:`ConstrainedLinearSystem`):

* :func:`synthesize_lyapunov` solves Seto and Sha's LMI (cvxpy + Clarabel, imported
  lazily) for a feedback ``K`` and the largest invariant ellipsoid
  ``E = {x^T P x <= level}``, and returns it only after the kernel has re-checked
  the :class:`LyapunovCertificate` without the solver;
* use 1, Black-Box Simplex: :class:`LyapunovChecker` certifies sequences that end in
  ``E`` with the command "engage K" (a :class:`~bbverify.plant.FeedbackModePlant`),
  and :class:`EllipsoidLBC` proposes them;
* use 2, classical Simplex: :class:`~bbverify.simplex.ClassicalSimplex`;
* :mod:`bbverify.lyapunov.scene` compares both on a double integrator
  (``bbverify compare simplex``).

Examples
--------
>>> from bbverify.lyapunov import ConstrainedLinearSystem, synthesize_lyapunov
>>> sys = ConstrainedLinearSystem(A=[[1.0, 0.1], [0.0, 1.0]], B=[[0.005], [0.1]],
...                               H=[[1, 0], [-1, 0], [0, 1], [0, -1]], h=[1, 1, 1, 1],
...                               umax=[1.0])
>>> cert = synthesize_lyapunov(sys)          # re-checked by the kernel before returning
>>> cert.K.shape, cert.level > 0
((1, 2), True)
"""

from bbverify.kernel.lyapunov import (
    ConstrainedLinearSystem,
    LyapunovCertificate,
    LyapunovRolloutCertificate,
    linear_problem,
)
from bbverify.lyapunov.checker import EllipsoidLBC, LyapunovChecker
from bbverify.lyapunov.synthesis import ellipsoid_volume, synthesize_lyapunov

__all__ = [
    "ConstrainedLinearSystem",
    "EllipsoidLBC",
    "LyapunovCertificate",
    "LyapunovChecker",
    "LyapunovRolloutCertificate",
    "ellipsoid_volume",
    "linear_problem",
    "synthesize_lyapunov",
]
