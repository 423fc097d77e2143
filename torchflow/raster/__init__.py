"""The rasteriser: near-plane clipping, watertight coverage, depth resolve, Fragments, interpolation, and
analytic antialiasing at silhouettes (the gradient where visibility changes)."""

from torchflow.raster.antialias import EdgeTopology, antialias, edge_topology
from torchflow.raster.fragments import Fragments
from torchflow.raster.interpolate import interpolate
from torchflow.raster.rasterize import rasterize

__all__ = ["EdgeTopology", "Fragments", "antialias", "edge_topology", "interpolate", "rasterize"]
