"""Set representations: ConvexSet, Box, Zonotope, Polygon."""

from reach.sets.base import ConvexSet
from reach.sets.box import Box
from reach.sets.polygon import Polygon
from reach.sets.zonotope import Zonotope

__all__ = ["Box", "ConvexSet", "Polygon", "Zonotope"]
