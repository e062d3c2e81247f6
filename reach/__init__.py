"""reach: sound set representations and linear reachability (part of the trusted base).

Imports only the standard library, numpy and ``bbverify.errors``. Conventions: points
and directions are 1-D arrays ``(n,)``; a zonotope's generator matrix is ``(n, p)`` with
one generator per column. Every approximation is named for its direction and says so
in a "Soundness" line; the float rounding margins all come from :mod:`reach._tolerance`.
"""

from reach.ops import (
    distance,
    is_disjoint,
    is_equivalent,
    is_subset,
    minkowski_sum,
    overapproximate,
)
from reach.reachability import (
    BlockLinearSystem,
    BlockReachPlan,
    BlockReachSequence,
    block_reach,
    reach_sequence,
)
from reach.sets import Box, ConvexSet, Polygon, Zonotope

__all__ = [
    "BlockLinearSystem",
    "BlockReachPlan",
    "BlockReachSequence",
    "Box",
    "ConvexSet",
    "Polygon",
    "Zonotope",
    "block_reach",
    "distance",
    "is_disjoint",
    "is_equivalent",
    "is_subset",
    "minkowski_sum",
    "overapproximate",
    "reach_sequence",
]
