"""Deformation: where an object's vertices are, in its own frame, at any real-valued time.

A `SceneObject` is rigid unless it has a `deformation`. A deformation gives the object-frame positions of
the mesh's vertices at time t (seconds, the scene clock), before the object's trajectory places them in
the world; the faces, uv and materials stay the mesh's own at every time. Every ground truth follows
from that alone: the surface point at a pixel is a face and its barycentrics, and at another time the
same barycentrics on the same face's moved vertices give the point.

`Deformation` is the interface (skins, `torchflow.scene.skinning.Skin`; parts moving rigidly on their
parent, `torchflow.scene.parts.PartMotion`, are others); `VertexAnimation` is keyframed vertices.
"""

from __future__ import annotations

import torch

from torchflow.errors import UserError
from torchflow.scene.trajectory import check_time

__all__ = ["Deformation", "VertexAnimation", "check_deformation", "face_parts"]


class Deformation:
    """Base class: object-frame vertex positions of one mesh at any real-valued time.

    Subclasses give `verts`; `face_rigid` and `face_solid` say what stays rigid (by default nothing:
    every face deforms, and no face bounds a solid, since a deformed surface may fold through itself).
    """

    def verts(self, t: float, rest: torch.Tensor) -> torch.Tensor:
        """(V, 3) float64 object-frame vertices at time `t` seconds.

        Args:
            t: a finite real number of seconds.
            rest: (V, 3) float64, the mesh's own vertices (`Mesh.verts`).
        """
        raise NotImplementedError

    def check(self, num_verts: int, name: str) -> None:
        """Raise a UserError naming `name` when the deformation does not fit a mesh of `num_verts`."""

    def face_rigid(self, faces: torch.Tensor) -> torch.Tensor:
        """(F,) bool: True for the faces whose three vertices move rigidly together (with the object or
        one rigid part of it), so that the face is not "non-rigid" (`nonrigid` output). Default: none."""
        return torch.zeros(faces.shape[0], dtype=torch.bool)

    def face_solid(self, faces: torch.Tensor, face_solid: torch.Tensor) -> torch.Tensor:
        """(F,) int64 solid ids that stay closed surfaces under the deformation, -1 for the others
        (`Mesh.face_solid`; the rasteriser skips a solid's back faces). Default: all -1."""
        return torch.full_like(face_solid, -1)

    def face_part(self, faces: torch.Tensor) -> torch.Tensor | None:
        """(F,) int64 the rigid part each face moves with (an id >= 0, the same for the faces of one part),
        -1 for a face moving with the object itself, -2 for a face that deforms; None (the default) for a
        deformation without rigid parts. Faces of two parts may meet in one plane at rest and part as
        they move, so they never count as one surface (`torchflow.render.refine.surface_ids`)."""
        return None


def check_deformation(deformation, num_verts: int, name: str) -> Deformation | None:
    """`deformation` after checking it is None or a `Deformation` that fits a mesh of `num_verts`."""
    if deformation is None:
        return None
    if not isinstance(deformation, Deformation):
        raise UserError(f"{name} must be None or a Deformation, got {type(deformation).__name__}")
    deformation.check(num_verts, name)
    return deformation


def face_parts(objects) -> torch.Tensor | None:
    """(F,) int64 over the packed faces of `objects` (`SceneObject`s, in order): each face's
    `Deformation.face_part` within its object, -1 for the faces of rigid objects and of deformations
    without parts; None where no object's deformation has parts."""
    parts = [None if o.deformation is None else o.deformation.face_part(o.mesh.faces) for o in objects]
    if all(p is None for p in parts):
        return None
    return torch.cat(
        [
            torch.full((o.mesh.num_faces,), -1, dtype=torch.int64) if p is None else p.to(torch.int64)
            for o, p in zip(objects, parts, strict=True)
        ]
    )


class VertexAnimation(Deformation):
    """Keyframed vertex positions: linear between keys, held before the first key and after the last.

    Args:
        times: (K,) strictly increasing finite seconds, K >= 1.
        verts: (K, V, 3) finite object-frame vertices per key, in the mesh's vertex order.
    """

    def __init__(self, times, verts):
        times = torch.as_tensor(times, dtype=torch.float64).reshape(-1)
        verts = torch.as_tensor(verts, dtype=torch.float64)
        if times.numel() < 1 or not bool(torch.isfinite(times).all()):
            raise UserError(f"VertexAnimation times must be K >= 1 finite seconds, got {times.tolist()}")
        if times.numel() > 1 and not bool((times[1:] > times[:-1]).all()):
            raise UserError(f"VertexAnimation times must be strictly increasing, got {times.tolist()}")
        if verts.dim() != 3 or verts.shape[0] != times.numel() or verts.shape[2] != 3:
            raise UserError(
                f"VertexAnimation verts must have shape (K, V, 3) with K = {times.numel()} keys, got "
                f"{tuple(verts.shape)}"
            )
        if not bool(torch.isfinite(verts).all()):
            raise UserError("VertexAnimation verts contain NaN or Inf")
        self.times, self.keys = times, verts

    def check(self, num_verts: int, name: str) -> None:
        if self.keys.shape[1] != num_verts:
            raise UserError(
                f"{name}: the vertex animation has {self.keys.shape[1]} vertices per key, the mesh has "
                f"{num_verts}"
            )

    def verts(self, t: float, rest: torch.Tensor) -> torch.Tensor:
        t = check_time(t)
        times, keys = self.times, self.keys
        if t <= float(times[0]):
            return keys[0]
        if t >= float(times[-1]):
            return keys[-1]
        k = int(torch.searchsorted(times, torch.tensor([t], dtype=torch.float64), right=True)) - 1
        w = (t - float(times[k])) / float(times[k + 1] - times[k])
        return torch.lerp(keys[k], keys[k + 1], w)
