"""Skins: linear blend skinning of a mesh on a jointed skeleton, as glTF 2.0 defines it.

A skeleton is a tree of joints, each with a local translation, rotation and scale (TRS) relative to its
parent; animation channels key some of those over time (LINEAR, STEP or CUBICSPLINE, glTF's samplers).
At a time, every joint's global (skeleton-space) transform is its parents' composed with its own, and a
vertex moves to

    v' = sum_i w_i * (G[j_i] @ inverse_bind[j_i]) @ v        (glTF 2.0, "Skins"),

with up to four (joint j_i, weight w_i) influences per vertex (glTF's JOINTS_0 / WEIGHTS_0). Weights:
every vertex's weights are divided by their sum (glTF asks for sums of 1, and quantised files miss that
by up to a few thousandths); a `UserWarning` says how many vertices were more than
`WEIGHT_SUM_TOLERANCE` off 1 before that. A negative, NaN or Inf weight, or a vertex whose weights sum
to 0, is refused.
"""

from __future__ import annotations

import bisect
import math
import warnings
from dataclasses import dataclass

import torch

from torchflow.errors import UserError
from torchflow.scene.deformation import Deformation
from torchflow.scene.trajectory import check_time

__all__ = [
    "INTERPOLATIONS",
    "PATHS",
    "WEIGHT_SUM_TOLERANCE",
    "Channel",
    "Skin",
    "quaternion_matrix",
    "sample_channel",
    "slerp",
]

PATHS = {"translation": 3, "rotation": 4, "scale": 3}
"""The joint properties a channel animates, with their number of components (glTF's target paths)."""
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
WEIGHT_SUM_TOLERANCE = 0.01
"""How far a vertex's weights may sum from 1 before `Skin` warns (it normalises them in any case)."""


@dataclass(frozen=True)
class Channel:
    """One animated property of one joint (a glTF animation channel with its sampler).

    Attributes:
        joint: the joint's index in the skin.
        path: "translation", "rotation" or "scale".
        times: (K,) strictly increasing seconds (skin time).
        values: (K, C) with C = 3, or 4 for rotations (unit quaternions x, y, z, w, as glTF); for
            CUBICSPLINE (K, 3, C): in-tangent, value, out-tangent of every key.
        interpolation: "LINEAR" (slerp for rotations), "STEP" or "CUBICSPLINE" (glTF's Hermite spline).
    """

    joint: int
    path: str
    times: torch.Tensor
    values: torch.Tensor
    interpolation: str = "LINEAR"


# Entry (r, c) of a unit quaternion's rotation matrix, as the usual formula writes it (1 - 2 (y y + z z),
# 2 (x y - z w), ...): BASE + FACTOR (q_a q_b + SIGN q_c q_d), with a * 4 + b in FIRST, c * 4 + d in SECOND.
_FIRST = [5, 1, 2, 1, 0, 6, 2, 6, 0]  # yy, xy, xz; xy, xx, yz; xz, yz, xx
_SECOND = [10, 11, 7, 11, 10, 3, 7, 3, 5]  # zz, zw, yw; zw, zz, xw; yw, xw, yy
_SIGN = torch.tensor([1.0, -1, 1, 1, 1, -1, -1, 1, 1], dtype=torch.float64)
_BASE = torch.tensor([1.0, 0, 0, 0, 1, 0, 0, 0, 1], dtype=torch.float64)
_FACTOR = torch.tensor([-2.0, 2, 2, 2, -2, 2, 2, 2, -2], dtype=torch.float64)


def quaternion_matrix(q: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) float64 rotation matrices of (..., 4) quaternions (x, y, z, w), normalised first."""
    q = q / torch.linalg.vector_norm(q, dim=-1, keepdim=True)
    products = (q[..., :, None] * q[..., None, :]).flatten(-2)  # ...×16: q_a q_b
    sign, base, factor = (v.to(q) for v in (_SIGN, _BASE, _FACTOR))
    matrix = base + factor * (products[..., _FIRST] + sign * products[..., _SECOND])
    return matrix.unflatten(-1, (3, 3))


def slerp(q0: torch.Tensor, q1: torch.Tensor, u: float) -> torch.Tensor:
    """(..., 4) spherical linear interpolation of unit quaternions along the shorter arc (glTF's rule).

    Args:
        q0, q1: (..., 4) unit quaternions (x, y, z, w).
        u: the fraction of the way from `q0` to `q1`, in [0, 1].
    """
    dot = (q0 * q1).sum(dim=-1, keepdim=True)
    q1, dot = torch.where(dot < 0.0, -q1, q1), dot.abs()
    near = dot > 1.0 - 1e-12
    lerped = torch.lerp(q0, q1, u)
    lerped = lerped / torch.linalg.vector_norm(lerped, dim=-1, keepdim=True)
    angle = torch.acos(dot.clamp(max=1.0))
    sine = torch.where(near, torch.ones_like(angle), torch.sin(angle))
    arc = (torch.sin((1.0 - u) * angle) / sine) * q0 + (torch.sin(u * angle) / sine) * q1
    return torch.where(near, lerped, arc)


class _ChannelGroup:
    """G channels that share key times, interpolation and path, sampled together (one key search, one
    batched interpolation): `joints` (G,) int64, `times` the K key times (floats), `values` (G, K, C) or
    (G, K, 3, C) for CUBICSPLINE."""

    def __init__(self, channels: list[Channel]):
        first = channels[0]
        self.path, self.interpolation = first.path, first.interpolation
        self.joints = torch.tensor([c.joint for c in channels], dtype=torch.int64)
        self.times = first.times.tolist()
        self.values = torch.stack([c.values for c in channels])
        cubic = self.interpolation == "CUBICSPLINE"
        keys = self.values[:, :, 1] if cubic else self.values
        self.first, self.last = self._unit(keys[:, 0]), self._unit(keys[:, -1])

    def _unit(self, value: torch.Tensor) -> torch.Tensor:
        if self.path != "rotation":
            return value
        return value / torch.linalg.vector_norm(value, dim=-1, keepdim=True)

    def sample(self, s: float) -> torch.Tensor:
        """(G, C) float64 values of the channels at skin time `s`, held at the first and last keys."""
        times, values = self.times, self.values
        if s <= times[0]:
            return self.first
        if s >= times[-1]:
            return self.last
        k = bisect.bisect_right(times, s) - 1
        if self.interpolation == "STEP":
            return values[:, k]
        span = times[k + 1] - times[k]
        u = (s - times[k]) / span
        if self.interpolation == "CUBICSPLINE":
            u2, u3 = u * u, u * u * u
            value = (
                (2 * u3 - 3 * u2 + 1) * values[:, k, 1]
                + span * (u3 - 2 * u2 + u) * values[:, k, 2]
                + (-2 * u3 + 3 * u2) * values[:, k + 1, 1]
                + span * (u3 - u2) * values[:, k + 1, 0]
            )
            return self._unit(value)
        if self.path == "rotation":
            return slerp(values[:, k], values[:, k + 1], u)
        return torch.lerp(values[:, k], values[:, k + 1], u)


def _channel_groups(channels) -> tuple[_ChannelGroup, ...]:
    """`channels` grouped by (path, interpolation, key times), in the order of their first channels."""
    groups: dict[tuple, list[Channel]] = {}
    for c in channels:
        groups.setdefault((c.path, c.interpolation, tuple(c.times.tolist())), []).append(c)
    return tuple(_ChannelGroup(group) for group in groups.values())


def sample_channel(channel: Channel, s: float) -> torch.Tensor:
    """(C,) float64 value of `channel` at skin time `s`, held at the first and last keys."""
    return _ChannelGroup([channel]).sample(s)[0]


def _tensor(value, shape: tuple, name: str, dtype=torch.float64) -> torch.Tensor:
    """`value` as a tensor of `shape` (None = any size there), finite, or a UserError naming `name`."""
    try:
        tensor = torch.as_tensor(value, dtype=dtype)
    except (TypeError, ValueError, RuntimeError) as error:
        raise UserError(f"{name} must be a numeric array of shape {shape}, got {value!r}") from error
    if tensor.dim() != len(shape) or any(
        n is not None and n != m for n, m in zip(shape, tensor.shape, strict=True)
    ):
        want = tuple("N" if n is None else n for n in shape)
        raise UserError(f"{name} must have shape {want}, got {tuple(tensor.shape)}")
    if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
        raise UserError(f"{name} contains NaN or Inf")
    return tensor


def _joint_order(parents: torch.Tensor) -> list[torch.Tensor]:
    """The joints level by level from the roots (each level's parents in earlier levels); a UserError
    naming `parents` for an index out of range or a cycle."""
    num = parents.numel()
    bad = (parents < -1) | (parents >= num)
    if bool(bad.any()):
        j = int(bad.nonzero()[0])
        raise UserError(f"parents[{j}] = {int(parents[j])} is out of range: -1 (root) or 0..{num - 1}")
    depth = torch.full((num,), -1, dtype=torch.int64)
    depth[parents == -1] = 0
    for level in range(1, num + 1):
        known = depth >= 0
        if bool(known.all()):
            break
        children = ~known & (parents >= 0)
        children &= known[parents.clamp(min=0)]
        depth[children] = level
    if bool((depth < 0).any()):
        j = int((depth < 0).nonzero()[0])
        raise UserError(f"parents forms a cycle through joint {j}: every joint must lead to a root (-1)")
    return [(depth == d).nonzero().reshape(-1) for d in range(int(depth.max()) + 1)]


def _check_channel(k: int, channel, num_joints: int) -> Channel:
    name = f"channels[{k}]"
    if not isinstance(channel, Channel):
        raise UserError(f"{name} must be a Channel, got {type(channel).__name__}")
    if isinstance(channel.joint, bool) or not isinstance(channel.joint, int):
        raise UserError(f"{name}.joint must be an int, got {channel.joint!r}")
    if not 0 <= channel.joint < num_joints:
        raise UserError(f"{name}.joint = {channel.joint} is out of range 0..{num_joints - 1}")
    if channel.path not in PATHS:
        raise UserError(f"{name}.path must be one of {sorted(PATHS)}, got {channel.path!r}")
    if channel.interpolation not in INTERPOLATIONS:
        raise UserError(
            f"{name}.interpolation must be one of {INTERPOLATIONS}, got {channel.interpolation!r}"
        )
    times = _tensor(channel.times, (None,), f"{name}.times")
    if times.numel() < 1 or (times.numel() > 1 and not bool((times[1:] > times[:-1]).all())):
        raise UserError(f"{name}.times must be K >= 1 strictly increasing seconds, got {times.tolist()}")
    size = PATHS[channel.path]
    shape = (times.numel(), 3, size) if channel.interpolation == "CUBICSPLINE" else (times.numel(), size)
    values = _tensor(channel.values, shape, f"{name}.values ({channel.path}, {channel.interpolation})")
    if channel.path == "rotation":
        keys = values[:, 1] if channel.interpolation == "CUBICSPLINE" else values
        if bool((torch.linalg.vector_norm(keys, dim=-1) < 1e-9).any()):
            raise UserError(f"{name}.values has a zero quaternion: rotations must be unit (x, y, z, w)")
        if channel.interpolation != "CUBICSPLINE":
            values = values / torch.linalg.vector_norm(values, dim=-1, keepdim=True)
    return Channel(channel.joint, channel.path, times, values, channel.interpolation)


class Skin(Deformation):
    """Linear blend skinning of a mesh on an animated skeleton (glTF 2.0's skins and animations).

    Args:
        parents: (J,) int, each joint's parent joint or -1 for a root; in any order (no cycles).
        translation, rotation, scale: (J, 3), (J, 4) quaternions (x, y, z, w) and (J, 3): each joint's
            rest local TRS relative to its parent (glTF's node TRS); local = T @ R @ S.
        inverse_bind: (J, 4, 4) inverse bind matrices (the mesh's frame into each joint's rest frame).
        joints: (V, 4) int joint indices of every vertex's influences (glTF's JOINTS_0).
        weights: (V, 4) float weights of those influences (WEIGHTS_0); normalised per vertex (see the
            module docstring).
        channels: `Channel`s animating the joints' local TRS; a path without a channel keeps its rest
            value. At most one channel per joint and path.
        speed: skin seconds per scene second.
        offset_s: skin time at scene time 0: skin time = t * speed + offset_s.
        loop: wrap skin time into [0, duration] (duration = the latest channel key time); else the
            animation holds its first and last keys.
        name: names the skin in errors and warnings.
        object_T_skeleton: (4, 4) invertible affine placing the skeleton (and the bind-pose mesh) in the
            object frame, e.g. a mesh file's axis conversion and a scene file's placement; None is the
            identity. `verts` takes and gives object-frame vertices: v' = M (sum_i w_i G IBM) M^-1 v.

    Raises:
        UserError: naming the argument: shapes, NaN or Inf, a joint index or parent out of range, a
            cycle, negative weights or a vertex whose weights sum to 0, channel times not strictly
            increasing, two channels on one joint and path.
    """

    def __init__(
        self,
        parents,
        translation,
        rotation,
        scale,
        inverse_bind,
        joints,
        weights,
        channels=(),
        *,
        speed: float = 1.0,
        offset_s: float = 0.0,
        loop: bool = True,
        name: str = "skin",
        object_T_skeleton=None,
    ):
        self.name = name
        placement = torch.eye(4, dtype=torch.float64) if object_T_skeleton is None else object_T_skeleton
        self.object_T_skeleton = _tensor(placement, (4, 4), f"{name}: object_T_skeleton")
        last_row = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
        if (
            not torch.equal(self.object_T_skeleton[3], last_row)
            or abs(float(torch.linalg.det(self.object_T_skeleton))) < 1e-12
        ):
            raise UserError(
                f"{name}: object_T_skeleton must be an invertible affine 4×4 (last row 0, 0, 0, 1)"
            )
        parents = _tensor(parents, (None,), f"{name}: parents", torch.int64)
        num = parents.numel()
        if num < 1:
            raise UserError(f"{name}: parents must name at least one joint")
        self.levels = _joint_order(parents)
        self.parents = parents
        self.translation = _tensor(translation, (num, 3), f"{name}: translation")
        self.rotation = _tensor(rotation, (num, 4), f"{name}: rotation")
        if bool((torch.linalg.vector_norm(self.rotation, dim=-1) < 1e-9).any()):
            raise UserError(f"{name}: rotation has a zero quaternion: rotations must be unit (x, y, z, w)")
        self.scale = _tensor(scale, (num, 3), f"{name}: scale")
        self.inverse_bind = _tensor(inverse_bind, (num, 4, 4), f"{name}: inverse_bind")
        self.joints = _tensor(joints, (None, 4), f"{name}: joints", torch.int64)
        self.weights = self._check_weights(weights, self.joints.shape[0], num)
        bad = (self.joints < 0) | (self.joints >= num)
        if bool(bad.any()):
            v, i = (int(x) for x in bad.nonzero()[0])
            raise UserError(
                f"{name}: joints[{v}, {i}] = {int(self.joints[v, i])} is out of range: the skin has {num} "
                f"joints (0..{num - 1})"
            )
        self.channels = tuple(_check_channel(k, c, num) for k, c in enumerate(channels))
        self.channel_groups = _channel_groups(self.channels)
        targets = [(c.joint, c.path) for c in self.channels]
        for k, target in enumerate(targets):
            if target in targets[:k]:
                raise UserError(
                    f"{name}: channels[{k}] animates joint {target[0]}'s {target[1]} a second time"
                )
        for value, key in ((speed, "speed"), (offset_s, "offset_s")):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise UserError(f"{name}: {key} must be a finite number, got {value!r}")
        self.speed, self.offset_s, self.loop = float(speed), float(offset_s), bool(loop)
        self.duration = max((float(c.times[-1]) for c in self.channels), default=0.0)
        self.bind_T_object = self.inverse_bind @ torch.linalg.inv(self.object_T_skeleton)
        self.bottom_row = last_row.expand(num, 1, 4)

    def _check_weights(self, weights, num_verts: int, num_joints: int) -> torch.Tensor:
        name = self.name
        if weights is None:
            raise UserError(f"{name}: weights is missing: a skin needs (V, 4) weights (glTF's WEIGHTS_0)")
        weights = _tensor(weights, (num_verts, 4), f"{name}: weights")
        if num_verts == 0:
            raise UserError(f"{name}: weights and joints are empty: a skin needs a weight for every vertex")
        if bool((weights < 0).any()):
            v = int((weights < 0).any(dim=1).nonzero()[0])
            raise UserError(f"{name}: weights[{v}] = {weights[v].tolist()} has a negative weight")
        total = weights.sum(dim=1, keepdim=True)
        if bool((total <= 0).any()):
            v = int((total[:, 0] <= 0).nonzero()[0])
            raise UserError(f"{name}: weights[{v}] are all 0: every vertex needs an influence")
        off = int(((total - 1).abs() > WEIGHT_SUM_TOLERANCE).sum())
        if off:
            warnings.warn(
                f"{name}: the weights of {off} of {num_verts} vertices do not sum to 1 (within "
                f"{WEIGHT_SUM_TOLERANCE}); they are divided by their sums",
                UserWarning,
                stacklevel=3,
            )
        return weights / total

    def check(self, num_verts: int, name: str) -> None:
        if self.weights.shape[0] != num_verts:
            raise UserError(
                f"{name}: the skin {self.name!r} has joints and weights for {self.weights.shape[0]} "
                f"vertices, the mesh has {num_verts}"
            )

    def skin_time(self, t: float) -> float:
        """Skin seconds at scene time `t`: t * speed + offset_s, wrapped into [0, duration] when looping."""
        s = check_time(t) * self.speed + self.offset_s
        if self.loop and self.duration > 0.0:
            s = math.fmod(s, self.duration)
            s = s + self.duration if s < 0.0 else s
        return s

    def local_trs(self, t: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(J, 3) translations, (J, 4) unit quaternions and (J, 3) scales of every joint at scene time `t`."""
        s = self.skin_time(t)
        trs = {
            "translation": self.translation.clone(),
            "rotation": self.rotation / torch.linalg.vector_norm(self.rotation, dim=-1, keepdim=True),
            "scale": self.scale.clone(),
        }
        for group in self.channel_groups:
            trs[group.path][group.joints] = group.sample(s)
        return trs["translation"], trs["rotation"], trs["scale"]

    def joint_matrices(self, t: float) -> torch.Tensor:
        """(J, 4, 4) float64 global (skeleton-space) transforms of every joint at scene time `t`."""
        translation, rotation, scale = self.local_trs(t)
        linear = torch.cat((quaternion_matrix(rotation) * scale[:, None, :], translation[:, :, None]), 2)
        local = torch.cat((linear, self.bottom_row), 1)  # J×4×4
        world = local.clone()
        for level in self.levels[1:]:
            world[level] = world[self.parents[level]] @ local[level]
        return world

    def verts(self, t: float, rest: torch.Tensor) -> torch.Tensor:
        skin = self.object_T_skeleton @ self.joint_matrices(t) @ self.bind_T_object  # J×4×4, object frame
        rest = torch.as_tensor(rest, dtype=torch.float64)
        matrix = skin[:, :3].index_select(0, self.joints.reshape(-1)).reshape(-1, 4, 3, 4)  # V×4×3×4
        placed = torch.einsum("vkij,vj->vki", matrix[..., :3], rest) + matrix[..., 3]  # V×4×3
        return torch.einsum("vk,vki->vi", self.weights, placed)

    def vertex_joint(self) -> torch.Tensor:
        """(V,) int64: the joint a vertex is bound to alone (one influence of weight 1), else -1."""
        nonzero = self.weights > 0
        single = nonzero.sum(dim=1) == 1
        joint = (self.joints * nonzero).sum(dim=1)
        return torch.where(single, joint, torch.full_like(joint, -1))

    def rigid_joints(self) -> torch.Tensor:
        """(J,) bool: joints whose global transform moves rigidly over time: no scale channel on them or
        an ancestor, and no rotation channel below a non-uniform rest scale (of an ancestor, or of a
        non-similarity `object_T_skeleton`), which would shear."""
        linear = self.object_T_skeleton[:3, :3]
        gram = linear.T @ linear
        similar = bool((gram - gram.diagonal().mean() * torch.eye(3, dtype=torch.float64)).abs().max() < 1e-9)
        num = self.parents.numel()
        scaled, turned = torch.zeros(num, dtype=torch.bool), torch.zeros(num, dtype=torch.bool)
        for channel in self.channels:
            (scaled if channel.path == "scale" else turned)[channel.joint] |= channel.path != "translation"
        uneven = (self.scale - self.scale.mean(dim=1, keepdim=True)).abs().amax(dim=1) > 1e-12
        sheared = turned & (not similar)  # a rotation below the placement's uneven scale
        for level in self.levels[1:]:
            parent = self.parents[level]
            scaled[level] |= scaled[parent]
            sheared[level] |= sheared[parent] | (uneven[parent] & turned[level])
            uneven[level] |= uneven[parent]
        return ~scaled & ~sheared

    def face_rigid(self, faces: torch.Tensor) -> torch.Tensor:
        """(F,) bool: faces whose three vertices are bound alone (weight 1) to one joint that moves
        rigidly (so a wheel bound to one spinning joint is rigid)."""
        joint = self.vertex_joint()
        rigid = self.rigid_joints()
        corner = joint[faces]  # F×3
        same = (corner[:, 0] == corner[:, 1]) & (corner[:, 1] == corner[:, 2]) & (corner[:, 0] >= 0)
        return same & rigid[corner[:, 0].clamp(min=0)]

    def face_part(self, faces: torch.Tensor) -> torch.Tensor:
        """(F,) int64: the joint a rigid face (`face_rigid`) is bound to, -2 for the faces that deform."""
        return torch.where(self.face_rigid(faces), self.vertex_joint()[faces[:, 0]], -2)

    def face_solid(self, faces: torch.Tensor, face_solid: torch.Tensor) -> torch.Tensor:
        """(F,) int64: the solids (`Mesh.face_solid`) kept closed and outward: those whose faces are all
        rigid (`face_rigid`) on one joint whose skinning matrix keeps orientation (det > 0), so that the
        whole surface moves as one rigid body after a fixed orientation-keeping affine map; every other
        face -1. (A solid whose vertices blend joints may fold or pass through itself as the joints turn,
        so nothing is claimed for it.)"""
        solids = int(face_solid.max()) + 1 if face_solid.numel() else 0
        if solids == 0:
            return face_solid
        joint = self.vertex_joint()[faces[:, 0]]
        skin = self.object_T_skeleton @ self.joint_matrices(0.0) @ self.bind_T_object
        upright = torch.linalg.det(skin[:, :3, :3]) > 0
        good = self.face_rigid(faces) & upright[joint.clamp(min=0)]
        index = face_solid.clamp(min=0)
        kept = torch.ones(solids, dtype=torch.bool).scatter_reduce(0, index, good, "amin")
        low = torch.full((solids,), joint.numel(), dtype=torch.int64).scatter_reduce(0, index, joint, "amin")
        high = torch.full((solids,), -1, dtype=torch.int64).scatter_reduce(0, index, joint, "amax")
        keep = kept & (low == high)
        return torch.where((face_solid >= 0) & keep[index], face_solid, -1)
