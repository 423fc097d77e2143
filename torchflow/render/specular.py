"""Materials: a view-dependent specular term on car paint, glass and a wet road (`Materials`).

Model. Over the Lambertian albedo ρ of every surface, a point of a chosen material reflects the sun
with the Blinn-Phong highlight (J. F. Blinn, "Models of light reflection for computer synthesized
pictures", SIGGRAPH 1977):

    L = ρ · (ambient + sun · max(0, n · l)) + k_s · sun · max(0, n · h)^s · [n · l > 0],

with n the face normal turned towards the camera, l the direction towards the sun, v the direction from
the point towards the camera and h = (l + v) / |l + v| the half vector, s = `Materials.shininess`. The
strength k_s is `Materials.specular` on car paint (`PAINTS`) and glass, and `wet_road` ·
`WET_SPECULAR` on the road (`ROAD`, `ROAD_PLAIN`), whose albedo a wet film darkens by the factor
1 − `WET_DARKENING` · `wet_road` (water in the pores of the asphalt sends less light back out). Every
other material keeps k_s = 0 and its albedo.

Only the specular term depends on v: it follows the camera over a surface (a highlight slides along a
car's side as the car passes), so brightness constancy breaks there and on the wet road, as it does on
real paint, glass and wet asphalt, and nowhere else. The ground truth is unchanged.
"""

from __future__ import annotations

import torch

from torchflow.scene.factors import Materials
from torchflow.scene.materials import PAINTS, Material

__all__ = ["DEFAULT_MATERIALS", "WET_DARKENING", "WET_SPECULAR", "blinn_phong", "material_tables"]

WET_SPECULAR = 0.5
"""k_s of a fully wet road (`wet_road` = 1)."""

WET_DARKENING = 0.4
"""The fraction of the road's albedo a fully wet film takes away."""

DEFAULT_MATERIALS = Materials(specular=0.5, shininess=64.0, wet_road=0.5)
"""The materials of an on-by-default specular factor (the figures of docs/benchmarks.md)."""

_GLOSSY = (*PAINTS, Material.GLASS)
_ROADS = (Material.ROAD, Material.ROAD_PLAIN)


def material_tables(face_material: torch.Tensor, materials: Materials, dtype: torch.dtype):
    """(albedo scale, k_s), both (F,) in `dtype` on `face_material`'s device: the factor on each face's
    albedo (1 but on a wet road) and its specular strength (module docstring)."""
    glossy = torch.isin(face_material, torch.tensor(_GLOSSY, device=face_material.device))
    road = torch.isin(face_material, torch.tensor(_ROADS, device=face_material.device))
    ones = torch.ones(face_material.shape, dtype=dtype, device=face_material.device)
    albedo = torch.where(road, 1.0 - WET_DARKENING * materials.wet_road, ones)
    strength = torch.where(
        glossy, materials.specular, torch.where(road, WET_SPECULAR * materials.wet_road, 0.0)
    )
    return albedo, strength.to(dtype)


def blinn_phong(
    normal: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    rx: torch.Tensor,
    ry: torch.Tensor,
    sun_cam: torch.Tensor,
    shininess: float,
) -> torch.Tensor:
    """(P,) max(0, n · h)^s at P points seen along the rays (rx, ry, 1) from the camera.

    Args:
        normal: (nx, ny, nz), each (P,), the unit normal at each point in camera axes.
        rx, ry: (P,) the ray of each point, normalised to z = 1 (`Intrinsics.pixel_rays`).
        sun_cam: (3,) unit direction towards the sun in camera axes.
        shininess: s >= 1.

    Example:
        >>> n = (torch.zeros(1), torch.zeros(1), -torch.ones(1))  # a plane facing the camera
        >>> blinn_phong(n, torch.zeros(1), torch.zeros(1), torch.tensor([0.0, 0.0, -1.0]), 64.0)
        tensor([1.])
    """
    sun = sun_cam.to(rx.dtype)
    inverse_length = (rx * rx + ry * ry).add_(1).rsqrt_()
    hx = sun[0] - rx * inverse_length  # v = -(rx, ry, 1) / |r|, towards the camera
    hy = sun[1] - ry * inverse_length
    hz = sun[2] - inverse_length
    n_h = normal[0] * hx + normal[1] * hy + normal[2] * hz
    n_h = n_h * (hx * hx + hy * hy + hz * hz).clamp(min=1e-30).rsqrt()
    return n_h.clamp(min=0).pow(shininess)
