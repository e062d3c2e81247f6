"""The paper's circle scenarios: aircraft evenly spaced on a circle, facing its centre."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bbverify.aircraft import f16
from bbverify.aircraft.fleet import FleetModel
from bbverify.errors import InvalidArgument

__all__ = ["PAPER_RESULTS", "CircleScenario"]

FloatArray = NDArray[np.float64]

#: The paper's (Mehmood et al., section 3.2 and appendix) minimum separations, ft.
PAPER_RESULTS: dict[tuple[int, int], dict[str, float | str]] = {
    (3, 90000): {"original": 175.0, "bsa_1500": 1602.0},
    (4, 70000): {"original": 5342.0, "bsa_1500": 1600.0},
    (7, 70000): {"original": 277.0, "bsa_1500": "safe", "bsa_1000": "safe", "bsa_500": "safe"},
    (15, 90000): {"original": "unsafe", "bsa_1500": 1500.5},
}


@dataclass(frozen=True)
class CircleScenario:
    """``n`` aircraft on a circle of ``diameter`` ft, facing its centre, as in the reference.

    Aircraft k sits at angle ``-pi/2 + 2 pi k / n`` on a circle of radius D/2 centred
    at (east, north) = (0, D/4) (the reference's offset), starts from the trim state
    with vt = ``speed``, heading toward the centre, at altitude ``altitude``, with the
    integrators at 0; its waypoint lies ``waypoint_distance`` ft straight ahead.
    """

    n: int
    diameter: float
    speed: float = 807.0
    altitude: float = 1000.0
    waypoint_distance: float = 100000.0

    def __post_init__(self) -> None:
        if int(self.n) != self.n or self.n < 1:
            raise InvalidArgument(f"n: expected an integer >= 1, got {self.n!r}")
        if not (math.isfinite(self.diameter) and self.diameter > 0):
            raise InvalidArgument(f"diameter: expected a positive number of feet, got {self.diameter!r}")

    def initial_state(self) -> FloatArray:
        """The fleet state ``(n, 16)``."""
        n, r = self.n, self.diameter / 2
        x = np.empty((n, f16.NUM_STATES))
        for k in range(n):
            # The float expressions are the reference's, bit for bit: exact
            # symmetry makes ACAS Xu's closest-intruder choice hinge on last bits.
            a = k * (2 * math.pi / n) - math.pi / 2
            east, north = r * math.cos(a), self.diameter / 4 + r * math.sin(a)
            psi = (math.pi - a) + math.pi / 2  # toward the centre (2 pi for k = 0)
            x[k] = f16.initial_state(self.speed, self.altitude, psi, north, east)
        return x

    def waypoints(self) -> FloatArray:
        """(north, east) waypoint of each aircraft, straight ahead."""
        x = self.initial_state()
        psi = x[:, f16.PSI]
        return np.stack([x[:, f16.PN] + self.waypoint_distance * np.cos(psi),
                         x[:, f16.PE] + self.waypoint_distance * np.sin(psi)], 1)

    def model(self, **kwargs: object) -> FleetModel:
        """The fleet model of this scenario (keyword arguments go to FleetModel)."""
        return FleetModel(self.waypoints(), h_set=self.altitude, v_set=self.speed, **kwargs)  # type: ignore[arg-type]
