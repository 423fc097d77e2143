"""The rasteriser: near-plane clipping, watertight coverage, depth resolve, Fragments, interpolation, and
analytic antialiasing at silhouettes (the gradient where visibility changes).

The public API, for users and for the other rooms of torchflow (nothing else of raster's stages is
imported from outside it):

- `rasterize` -> `Fragments`, `interpolate`, `antialias` (with `edge_topology`): a view's raster and
  what is formed from it.
- `rasterize_subsamples` -> `SubsampleFragments`: the k× raster at the subsamples of a few pixels only,
  the same face ids, depth and barycentrics as `rasterize` there (adaptive supersampling).
- Plane set-up and per-pixel hits (`torchflow.raster.planes`): `face_plane`, `inverse_depth_plane`,
  `ray_plane_coefficients`, `plane_hits`; whoever reasons about a face's plane forms it with these, so
  its numbers agree bit for bit with the rasteriser's.
- Coverage stages other searches reuse (`torchflow.raster.coverage`): `CameraBatch`, `clip_near`,
  `sort_by_v`, and `budget_slices` to cut work into slices of bounded memory.
"""

from torchflow.raster.antialias import EdgeTopology, antialias, edge_topology
from torchflow.raster.coverage import CameraBatch, budget_slices, clip_near, sort_by_v
from torchflow.raster.fragments import Fragments
from torchflow.raster.interpolate import interpolate
from torchflow.raster.planes import face_plane, inverse_depth_plane, plane_hits, ray_plane_coefficients
from torchflow.raster.rasterize import rasterize
from torchflow.raster.subsample import SubsampleFragments, rasterize_subsamples

__all__ = [
    "CameraBatch",
    "EdgeTopology",
    "Fragments",
    "SubsampleFragments",
    "antialias",
    "budget_slices",
    "clip_near",
    "edge_topology",
    "face_plane",
    "interpolate",
    "inverse_depth_plane",
    "plane_hits",
    "rasterize",
    "rasterize_subsamples",
    "ray_plane_coefficients",
    "sort_by_v",
]
