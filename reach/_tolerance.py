"""The only source of numerical tolerances in reach/ (and in the reachability kernel).

Every checker-facing query of the set library (``box``, ``support``, ``distance`` and
the reach-set propagation) is made sound against floating-point rounding by an
explicit outward margin computed here from the magnitudes involved. Nothing else in
reach/ may invent an epsilon.

The bound
---------
Let ``u = 2**-53`` be the unit roundoff of IEEE-754 binary64 (round to nearest) and
``gamma_m = m u / (1 - m u)`` (Higham, *Accuracy and Stability of Numerical
Algorithms*, 2nd ed., 2002, Lemma 3.1 and eq. 3.5). For any evaluation order of a sum
of ``m`` products, the computed value satisfies::

    |fl(sum_i a_i b_i) - sum_i a_i b_i| <= gamma_m * sum_i |a_i| |b_i|.

Pairwise summation (numpy) and fused multiply-add (BLAS) only tighten this bound.
We call ``M = sum_i |a_i| |b_i|`` the *magnitude* of the computation; for a chain of
operations it is the sum of the absolute values of every term that enters the result
(e.g. for a zonotope support ``|d|.|c| + sum_j |d|.|g_j|``).

:func:`margin` returns ``2 * gamma_(m + 4) * M + TINY``. The factor 2 and the
``+ 4`` cover the rounding of the margin computation itself, the final additions
and subtractions a query performs on top of its sums, and the square root of a
Euclidean norm (relative error at most ``u``); ``TINY = 2**-1000`` covers gradual
underflow (each product of normal numbers that underflows loses at most
``2**-1074`` absolutely). The margin is deliberately generous: it is a few hundred
ulps of the magnitude, far below any physical tolerance, and it is never
subtracted from a bound that could then go the wrong way.

Assumptions: binary64 arithmetic with round-to-nearest (numpy's default), no
``-ffast-math`` style reassociation that breaks the gamma bound (numpy and BLAS do not
use it), and finite inputs (every constructor rejects NaN and inf).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "TINY",
    "UNIT_ROUNDOFF",
    "gamma",
    "margin",
    "round_up",
]

#: Unit roundoff of binary64, round to nearest.
UNIT_ROUNDOFF: float = 2.0**-53
#: Absolute slack for gradual underflow (much larger than the smallest subnormal).
TINY: float = 2.0**-1000


@functools.lru_cache(maxsize=256)
def gamma(n_terms: int) -> float:
    """Return Higham's ``gamma_m = m u / (1 - m u)`` for ``m = n_terms``.

    Parameters
    ----------
    n_terms : int
        Number of rounded operations in the longest dependency chain (for a dot
        product: its length). Must satisfy ``m u < 1/2``.

    Returns
    -------
    float
        The relative error bound, rounded up by one ulp.
    """
    m = max(int(n_terms), 1)
    mu = m * UNIT_ROUNDOFF
    if mu >= 0.5:
        # Never happens for the sizes of this library (m ~ 1e15), but a silent wrong
        # bound would be worse than an error.
        raise OverflowError(f"gamma: n_terms={m} is too large for a rounding bound")
    return math.nextafter(mu / (1.0 - mu), math.inf)


def margin(magnitude: ArrayLike, n_terms: int) -> NDArray[np.float64]:
    """Return the outward rounding margin for computations of the given magnitude.

    Parameters
    ----------
    magnitude : array_like
        ``M >= 0``: the sum of absolute values of every term entering the computed
        quantity (elementwise for arrays).
    n_terms : int
        Length of the longest sum (number of terms) in the computation.

    Returns
    -------
    numpy.ndarray
        ``2 * gamma(n_terms + 4) * M + TINY``, elementwise; a bound on the absolute
        rounding error of the computed quantity.

    Notes
    -----
    See the module docstring for the derivation.
    """
    return 2.0 * gamma(int(n_terms) + 4) * np.abs(magnitude) + TINY


def round_up(x: ArrayLike, n_terms: int) -> NDArray[np.float64]:
    """Inflate a computed non-negative bound so that it bounds its exact value.

    Used for error bounds that are themselves computed in floating point (e.g. the
    accumulated reach-set rounding radius): ``x * (1 + 2 gamma(n_terms + 4)) + TINY``.

    Parameters
    ----------
    x : array_like
        Computed non-negative quantities, each a sum of at most ``n_terms`` products
        of non-negative numbers.
    n_terms : int
        Length of the longest such sum.

    Returns
    -------
    numpy.ndarray
        An upper bound of the exact value of each entry.
    """
    return np.asarray(x, dtype=np.float64) * (1.0 + 2.0 * gamma(int(n_terms) + 4)) + TINY
