"""The F-16 reference's (AeroBench ``acasxu`` branch) scenario conventions, for replay.

These reproduce how the reference sets up its examples, so that recorded runs can
be replayed through this package's autopilots without the ACAS Xu networks:

* :data:`WP_EXAMPLE_WAYPOINTS`: the waypoints (E, N, h) of its waypoint example;
* :func:`straight_ahead_waypoint`: the point 100000 ft straight ahead at the
  start altitude that the reference gives every aircraft (equipped aircraft use
  only its altitude; non-equipped ones fly toward it);
* :func:`acas_replay`: modes and parameters flying recorded advisories.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bbverify.aircraft.f16 import _constants as k
from bbverify.aircraft.f16._validate import as_rows
from bbverify.aircraft.f16.autopilots import (
    BANK_HOLD,
    NUM_PARAMS,
    WAYPOINT,
    advisory_params,
)
from bbverify.errors import DimensionMismatch, InvalidArgument

__all__ = ["WP_EXAMPLE_WAYPOINTS", "acas_replay", "straight_ahead_waypoint"]

#: The reference's waypoint example: (east, north, altitude) in ft.
WP_EXAMPLE_WAYPOINTS: tuple[tuple[float, float, float], ...] = (
    (1000.0, 3000.0, 4000.0),
    (3000.0, 8000.0, 3900.0),
    (-1000.0, 18000.0, 3750.0),
    (500.0, 28000.0, 4000.0),
)


def straight_ahead_waypoint(
    x: ArrayLike, distance: float = 1e5
) -> tuple[float, float, float]:
    """The point ``distance`` ft straight ahead of one aircraft, at its altitude.

    Parameters
    ----------
    x : array_like, (16,)
        One aircraft's state (heading psi: 0 = north, positive toward east).
    distance : float
        ft (the reference uses 100000).

    Returns
    -------
    (E, N, h) : tuple of float
        East, north (ft) and the aircraft's altitude.

    Raises
    ------
    DimensionMismatch, InvalidArgument
        x is not one finite 16-state.
    """
    xs, _ = as_rows("straight_ahead_waypoint", "x", x, k.NUM_STATES)
    if xs.shape[0] != 1:
        raise DimensionMismatch(
            f"straight_ahead_waypoint: x must be one state (16,), got {xs.shape[0]} rows"
        )
    s = xs[0]
    heading = math.pi / 2 - s[k.PSI]
    return (
        float(s[k.PE] + distance * math.cos(heading)),
        float(s[k.PN] + distance * math.sin(heading)),
        float(s[k.H]),
    )


def acas_replay(
    x0: ArrayLike, decision_cmd: ArrayLike, n_segments: int | None = None
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Segment modes and parameters that fly recorded ACAS Xu advisories as the reference does.

    The first ``decision_cmd.shape[1]`` aircraft are equipped: in segment s each
    flies ``BANK_HOLD`` at the bank set point of advisory ``decision_cmd[s]``,
    holding its start altitude and start speed. The others fly ``WAYPOINT`` toward
    :func:`straight_ahead_waypoint` at their start speed.

    Parameters
    ----------
    x0 : array_like, (N, 16)
        Start states.
    decision_cmd : array_like of int, (D, n_acas)
        The advisory flown after each decision (0 COC .. 4 SR), one decision per
        segment.
    n_segments : int, optional
        Number of segments S (default D); S <= D.

    Returns
    -------
    modes : (S, N) int64
    params : (S, N, NUM_PARAMS) float64

    Raises
    ------
    DimensionMismatch, InvalidArgument
        Bad shapes, more equipped aircraft than aircraft, S > D, bad advisory codes.
    """
    xs, _ = as_rows("acas_replay", "x0", x0, k.NUM_STATES)
    cmd = np.asarray(decision_cmd)
    if cmd.ndim != 2 or cmd.shape[1] > xs.shape[0]:
        raise DimensionMismatch(
            f"acas_replay: decision_cmd must have shape (D, n_acas <= {xs.shape[0]}), got {cmd.shape}"
        )
    segs = cmd.shape[0] if n_segments is None else int(n_segments)
    if not 1 <= segs <= cmd.shape[0]:
        raise InvalidArgument(
            f"acas_replay: n_segments must be in 1..{cmd.shape[0]}, got {n_segments}"
        )
    n = xs.shape[0]
    modes = np.zeros((segs, n), dtype=np.int64)
    params = np.zeros((segs, n, NUM_PARAMS))
    for a in range(n):
        h, v = xs[a, k.H], xs[a, k.VT]
        if a < cmd.shape[1]:
            modes[:, a] = BANK_HOLD
            params[:, a] = advisory_params(cmd[:segs, a], h, v)
        else:
            east, north, _ = straight_ahead_waypoint(xs[a])
            modes[:, a] = WAYPOINT
            params[:, a] = [east, north, h, v]
    return modes, params
