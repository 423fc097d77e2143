"""Rigid parts moving on their object: wheels spinning and steering, doors, a turret.

A `PartMotion` is a `torchflow.scene.deformation.Deformation` made of rigid parts: each part is a set of
the mesh's vertices and a motion giving parent_T_part(t), a (4, 4) float64 rigid transform applied to the
part's rest vertices (the mesh's own, in the object frame). A part may ride on another (a steering knuckle
carrying a spinning wheel): its pose in the object frame is then object_T_parent(t) · parent_T_part(t),
the parent's own composed the same way. Vertices in no part move with the object.

A motion is anything with `pose(t)` giving that rigid transform: `Spin` (a constant rate about an axis),
`torchflow.scene.trajectory.Keyframes` (poses at times, linear in position and slerp in rotation, held
outside the keys), `Static`, or `Rolling` (a wheel rolling without slipping on its object's trajectory,
steering with its curvature).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import torch

from torchflow.errors import UserError
from torchflow.scene import transforms
from torchflow.scene.deformation import Deformation
from torchflow.scene.odometry import Odometer
from torchflow.scene.trajectory import check_time, rigid_pose

__all__ = ["Part", "PartMotion", "Rolling", "Spin", "rotation_about"]


def rotation_about(axis, angle_rad: float) -> torch.Tensor:
    """(3, 3) float64 right-handed rotation by `angle_rad` about the unit `axis` (3,) (Rodrigues' formula)."""
    a = torch.as_tensor(axis, dtype=torch.float64)
    k = torch.tensor([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]], dtype=torch.float64)
    return torch.eye(3, dtype=torch.float64) + math.sin(angle_rad) * k + (1 - math.cos(angle_rad)) * (k @ k)


def _about(centre: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """(4, 4) the rotation about the point `centre`: T(c) · R · T(-c)."""
    return transforms.rigid(rotation, centre - rotation @ centre)


def _vector3(value, name: str) -> torch.Tensor:
    vector = torch.as_tensor(value, dtype=torch.float64).reshape(-1)
    if vector.numel() != 3 or not bool(torch.isfinite(vector).all()):
        raise UserError(f"{name} must be three finite numbers, got {value!r}")
    return vector


def _finite(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise UserError(f"{name} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True, init=False, eq=False)
class Spin:
    """A constant spin about an axis through a point: parent_T_part(t) = T(c) · Rot(axis, rate·t + phase)
    · T(-c), right-handed about `axis`.

    Args:
        axis: (3,) direction of the axis (normalised here; not zero).
        rate_deg_s: degrees per second (negative: the other way).
        centre: (3,) a point on the axis, in the parent's frame (the object frame for a top-level part).
        phase_deg: the angle at t = 0.
    """

    axis: torch.Tensor
    rate_deg_s: float
    centre: torch.Tensor
    phase_deg: float

    def __init__(self, axis, rate_deg_s: float, centre=(0.0, 0.0, 0.0), phase_deg: float = 0.0):
        axis = _vector3(axis, "Spin axis")
        if float(axis.norm()) == 0:
            raise UserError("Spin axis must not be zero, got (0, 0, 0)")
        object.__setattr__(self, "axis", axis / axis.norm())
        object.__setattr__(self, "rate_deg_s", _finite(rate_deg_s, "Spin rate_deg_s"))
        object.__setattr__(self, "centre", _vector3(centre, "Spin centre"))
        object.__setattr__(self, "phase_deg", _finite(phase_deg, "Spin phase_deg"))

    def pose(self, t: float) -> torch.Tensor:
        angle = math.radians(self.rate_deg_s * check_time(t) + self.phase_deg)
        return _about(self.centre, rotation_about(self.axis, angle))


class Rolling:
    """A wheel rolling without slipping on its object's trajectory, its axle along the object's +y.

    The spin angle is θ(t) = d(t) / radius about +y through `centre`, d(t) the signed distance the object
    has travelled along its own +x since t = 0 (`torchflow.scene.odometry.Odometer`: closed forms for
    `ConstantVelocity` and `Keyframes`), so a forward-rolling wheel's lowest point is at rest on the road.
    A steering wheel (`wheelbase` given) also turns about the object's +z through `centre` by the
    kinematic bicycle model's front-wheel angle δ(t) = atan(wheelbase · κ(t)) (Rajamani, *Vehicle Dynamics
    and Control*, 2nd ed., 2012, §2.2: tan δ = L / R), κ = yaw rate / forward speed the path's curvature:
    parent_T_part(t) = T(c) · Rz(δ) · Ry(θ) · T(-c). Both front wheels take the same δ.

    On a straight path every wheel's contact point is at rest. On a curve the spin follows the object's
    origin, not each wheel: a wheel beside the origin's path travels farther or less than d(t), and a
    wheel ahead of or behind the origin moves sideways at (its offset along x) · yaw rate, which δ (set
    for an origin on the rear axle) does not cancel; so its contact point slips (a bus of
    `torchflow.scene.builders.vehicles`, its origin between the axles, at 8 m/s on a 20 m radius: about
    1 m/s at the front and rear left contact points).

    Args:
        trajectory: the object's trajectory (world_T_object(t)).
        radius: the wheel's radius, metres (> 0).
        centre: (3,) the wheel's centre in the object frame, metres.
        wheelbase: None (a wheel that does not steer), or the distance in metres (> 0) from the rear
            axle to this wheel's axle.
    """

    def __init__(self, trajectory, radius: float, centre, wheelbase: float | None = None):
        self.odometer = Odometer(trajectory)
        self.radius = _finite(radius, "Rolling radius")
        if self.radius <= 0:
            raise UserError(f"Rolling radius must be > 0 metres, got {radius!r}")
        self.centre = _vector3(centre, "Rolling centre")
        if wheelbase is not None and not _finite(wheelbase, "Rolling wheelbase") > 0:
            raise UserError(f"Rolling wheelbase must be None or > 0 metres, got {wheelbase!r}")
        self.wheelbase = None if wheelbase is None else float(wheelbase)

    def on(self, trajectory) -> Rolling:
        """The same wheel (radius, centre, wheelbase) rolling on another `trajectory` of its object (one
        that replaces the object's, so that the wheel keeps reading the path the object drives)."""
        return Rolling(trajectory, self.radius, self.centre, self.wheelbase)

    def spin_angle(self, t: float) -> float:
        """θ(t) in radians about the axle (+y): distance travelled / radius."""
        return self.odometer.distance(t) / self.radius

    def steering_angle(self, t: float) -> float:
        """δ(t) in radians about +z (positive: to the left): atan(wheelbase · curvature); 0 without a
        wheelbase."""
        if self.wheelbase is None:
            return 0.0
        return math.atan(self.wheelbase * self.odometer.curvature(t))

    def pose(self, t: float) -> torch.Tensor:
        theta = self.spin_angle(t)
        c, s = math.cos(theta), math.sin(theta)
        rotation = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=torch.float64)
        if self.wheelbase is not None:
            rotation = rotation_about((0.0, 0.0, 1.0), self.steering_angle(t)) @ rotation
        return _about(self.centre, rotation)


@dataclass(frozen=True, eq=False)
class Part:
    """One rigid part of a mesh.

    Attributes:
        name: a label (unique within its PartMotion; object metadata lists parts by it).
        verts: (N,) int64 indices of the mesh vertices that move with the part (N >= 1, no repeats).
        motion: its motion, anything with `pose(t)` giving parent_T_part (4, 4) rigid (`Spin`,
            `Rolling`, `torchflow.scene.trajectory.Keyframes`, ...).
        parent: None (the part moves on the object), or the name of an earlier part it rides on.
    """

    name: str
    verts: torch.Tensor
    motion: object
    parent: str | None = None


class PartMotion(Deformation):
    """Rigid parts moving on their object (module docstring): every part's vertices are placed by
    object_T_part(t), the composition of the motions from the top-level part down.

    Args:
        parts: the parts (`Part`), each parent before its children; vertex sets disjoint.

    Raises:
        UserError: a part's vertex indices are not a non-empty 1-D set of ints >= 0, two parts share a
            vertex or a name, a parent is not an earlier part's name, or a motion's pose at t = 0 is not
            rigid (each message names the part).
    """

    def __init__(self, parts: Sequence[Part]):
        parts = tuple(parts)
        if not parts or not all(isinstance(p, Part) for p in parts):
            raise UserError(f"PartMotion parts must be a non-empty sequence of Part, got {parts!r}")
        names: dict[str, int] = {}
        owner: dict[int, str] = {}
        self.parts, self.vert_sets, self.parents = parts, [], []
        for k, part in enumerate(parts):
            label = f"PartMotion parts[{k}] ({part.name!r})"
            if part.name in names:
                raise UserError(f"{label}: name already used by parts[{names[part.name]}]")
            verts = torch.as_tensor(part.verts)
            if verts.dtype not in (torch.int32, torch.int64) or verts.dim() != 1 or verts.numel() == 0:
                raise UserError(
                    f"{label}: verts must be a non-empty 1-D integer tensor of vertex indices, got "
                    f"{verts.dtype} {tuple(verts.shape)}"
                )
            verts = verts.to(torch.int64)
            if int(verts.min()) < 0:
                raise UserError(f"{label}: verts must be vertex indices >= 0, got {int(verts.min())}")
            unique = torch.unique(verts)
            if unique.numel() != verts.numel():
                raise UserError(f"{label}: verts repeat a vertex index")
            shared = [int(v) for v in unique.tolist() if int(v) in owner]
            if shared:
                raise UserError(
                    f"{label}: verts share vertex {shared[0]} with part {owner[shared[0]]!r} (parts are "
                    f"disjoint)"
                )
            owner.update(dict.fromkeys(unique.tolist(), part.name))
            if part.parent is not None and part.parent not in names:
                raise UserError(
                    f"{label}: parent {part.parent!r} is not the name of an earlier part (known: "
                    f"{sorted(names)})"
                )
            if not callable(getattr(part.motion, "pose", None)):
                raise UserError(f"{label}: motion must have a pose(t) method, got {part.motion!r}")
            rigid_pose(part.motion.pose(0.0), f"{label}: motion.pose(0)")
            names[part.name] = k
            self.vert_sets.append(verts)
            self.parents.append(None if part.parent is None else names[part.parent])

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parts]

    def check(self, num_verts: int, name: str) -> None:
        for part, verts in zip(self.parts, self.vert_sets, strict=True):
            if int(verts.max()) >= num_verts:
                raise UserError(
                    f"{name}: part {part.name!r} verts index vertex {int(verts.max())}, the mesh has "
                    f"{num_verts} vertices (0..{num_verts - 1})"
                )

    def part_poses(self, t: float) -> torch.Tensor:
        """(P, 4, 4) float64 object_T_part of every part at `t` seconds, in the order of `parts`."""
        t = check_time(t)
        poses: list[torch.Tensor] = []
        for part, parent in zip(self.parts, self.parents, strict=True):
            own = torch.as_tensor(part.motion.pose(t), dtype=torch.float64)
            poses.append(own if parent is None else poses[parent] @ own)
        return torch.stack(poses)

    def verts(self, t: float, rest: torch.Tensor) -> torch.Tensor:
        out = rest.clone()
        for pose, verts in zip(self.part_poses(t), self.vert_sets, strict=True):
            out[verts] = transforms.apply(pose, rest[verts])
        return out

    def on(self, trajectory) -> PartMotion:
        """The same parts with every `Rolling` motion rolling on `trajectory` (`Rolling.on`), the object's
        new trajectory; the other motions, relative to their parent alone, are kept."""
        return PartMotion(
            [
                replace(part, motion=part.motion.on(trajectory)) if isinstance(part.motion, Rolling) else part
                for part in self.parts
            ]
        )

    def vert_part(self, num_verts: int) -> torch.Tensor:
        """(V,) int64 the part of every vertex, -1 for vertices moving with the object."""
        label = torch.full((num_verts,), -1, dtype=torch.int64)
        for k, verts in enumerate(self.vert_sets):
            label[verts] = k
        return label

    def face_part(self, faces: torch.Tensor) -> torch.Tensor:
        """(F,) int64 the part of every face (its index in `parts`), -1 for a face moving with the object,
        -2 for a face whose vertices are in different parts (it deforms)."""
        num_verts = int(faces.max()) + 1 if faces.numel() else 0
        num_verts = max(num_verts, max(int(v.max()) + 1 for v in self.vert_sets))
        corner = self.vert_part(num_verts)[faces]  # F×3
        same = (corner == corner[:, :1]).all(1)
        return torch.where(same, corner[:, 0], -2)

    def face_rigid(self, faces: torch.Tensor) -> torch.Tensor:
        """(F,) bool: True for every face whose three vertices move together (all in one part, or all with
        the object), which is every face of parts that are whole pieces of the mesh."""
        return self.face_part(faces) != -2

    def face_solid(self, faces: torch.Tensor, face_solid: torch.Tensor) -> torch.Tensor:
        """(F,) int64: a solid's id where all its faces move together (one part, or the object), -1 for
        the faces of a solid split between parts (its surface opens as they move)."""
        if face_solid.numel() == 0 or int(face_solid.max()) < 0:
            return face_solid.clone()
        group = self.face_part(faces)
        inside = face_solid >= 0
        solids = int(face_solid.max()) + 1
        index = face_solid.clamp(min=0)
        low = torch.full((solids,), 1 << 40, dtype=torch.int64).scatter_reduce(
            0, index[inside], group[inside], "amin"
        )
        high = torch.full((solids,), -(1 << 40), dtype=torch.int64).scatter_reduce(
            0, index[inside], group[inside], "amax"
        )
        whole = (low == high) & (low != -2)
        return torch.where(inside & whole[index], face_solid, -1)
