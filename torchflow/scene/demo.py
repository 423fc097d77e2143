"""The built-in demo driving view: a straight urban road with sidewalks, kerbs, a cross road and box
buildings, seen from an on-board camera (the paper's camera: 640×480, 35 mm lens on a 36 mm film back).

World frame: ISO 8855 vehicle axes, x forward along the road, y to the left, z up, in metres; the road
surface is z = 0. The camera sits 1.5 m above the right-hand lane and looks along +x.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torchflow.camera import Intrinsics
from torchflow.scene import primitives, transforms, urban


@dataclass(frozen=True)
class TriangleView:
    """Triangles in the world frame and one camera looking at them.

    Attributes:
        verts_world: (V, 3) float64 world-space vertices.
        faces: (F, 3) int64.
        face_object: (F,) int64 id per face (the demo uses the material id).
        world_T_camera: (4, 4) float64 pose of the camera (OpenCV axes) in the world.
        intrinsics: the camera's intrinsics.
        face_solid: optional (F,) int64 solid id per face (`Mesh.face_solid`), for `rasterize`.
    """

    verts_world: torch.Tensor
    faces: torch.Tensor
    face_object: torch.Tensor
    world_T_camera: torch.Tensor  # noqa: N815 - frame names follow dst_T_src
    intrinsics: Intrinsics
    face_solid: torch.Tensor | None = None

    def verts_camera(self, dtype: torch.dtype = torch.float32, device=None) -> torch.Tensor:
        """(V, 3) camera-space vertices: composed in float64, then cast to `dtype`."""
        camera_T_world = transforms.inverse(self.world_T_camera)  # noqa: N806
        return transforms.apply(camera_T_world, self.verts_world).to(dtype=dtype, device=device)

    def subdivided(self, n: int) -> TriangleView:
        """The same view with every triangle split into n² (see `primitives.subdivide`)."""
        verts, faces, parent = primitives.subdivide(self.verts_world, self.faces, n)
        solid = None if self.face_solid is None else self.face_solid[parent]  # a split solid stays closed
        pose, intrinsics = self.world_T_camera, self.intrinsics
        return TriangleView(verts, faces, self.face_object[parent], pose, intrinsics, solid)


def demo_view(seed: int = 0, width: int = 640, height: int = 480) -> TriangleView:
    """The demo driving view, about 3.4k triangles: road, sidewalks, kerbs, a cross road, ~40 buildings.

    It is the static street of the urban scenario (`torchflow.scene.urban.street`) seen from a camera
    1.5 m above the right-hand lane, looking along the road; deterministic for a given seed.
    """
    mesh = urban.street(seed=seed)
    intrinsics = Intrinsics.from_focal_length(35.0, 36.0, width, height)
    pose = transforms.rigid(transforms.WORLD_R_CAMERA, (0.0, -1.75, 1.5))
    return TriangleView(mesh.verts, mesh.faces, mesh.face_material, pose, intrinsics, mesh.face_solid)
