"""A low-poly human body for skinning: one mesh in its bind pose (standing, arms down, facing +x) with its
joint hierarchy and four (joint, weight) influences per vertex, and the two-link leg and arm geometry
the walking and pedalling cycles solve.

Proportions are fractions of the standing height H (Drillis and Contini's segment table as given in
D. A. Winter, "Biomechanics and Motor Control of Human Movement", fig. 4.1): hip joint 0.530 H, knee
0.285 H, ankle 0.039 H, shoulder 0.818 H, elbow 0.630 H, wrist 0.485 H, chin 0.870 H, foot length
0.152 H. `build` scales every width and depth, not the heights.

Joints (`JOINTS`, in this order; parents first): pelvis (the root), chest, head, left shoulder, left
elbow, right shoulder, right elbow, left hip, left knee, left ankle, right hip, right knee, right ankle.
Every limb is a tube of rings around its bone; the rings at an elbow, knee, hip or waist blend the two
joints (a smooth bend), the rest follow one joint alone; the head, the hands (on the elbows) and the
feet (on the ankles) are bound to one joint with weight 1, so they move rigidly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from torchflow.caches import memoize
from torchflow.errors import UserError
from torchflow.scene.builders.shapes import spheroid
from torchflow.scene.classes import SemanticClass
from torchflow.scene.materials import Material
from torchflow.scene.mesh import Mesh
from torchflow.scene.primitives import box

__all__ = ["BODY_MATERIAL", "JOINTS", "PARENTS", "Body", "Looks", "body", "two_link"]

JOINTS = (
    "pelvis", "chest", "head", "shoulder_l", "elbow_l", "shoulder_r", "elbow_r",
    "hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r",
)  # fmt: skip
PARENTS = (-1, 0, 1, 1, 3, 1, 5, 0, 7, 8, 0, 10, 11)
"""Each joint's parent in `JOINTS` (-1: the root)."""
BODY_MATERIAL = Material.SIDEWALK
"""The material of every face of a body: a fine light-grey grain, tinted by the vertex colours."""
_J = {name: k for k, name in enumerate(JOINTS)}
_SIDES = 8


@dataclass(frozen=True)
class Looks:
    """Colours of a body, linear RGB in [0, 1]: skin (head, neck, hands), shirt (chest, arms), trousers
    (hips, legs) and shoes."""

    skin: tuple[float, float, float] = (0.55, 0.38, 0.28)
    shirt: tuple[float, float, float] = (0.2, 0.3, 0.55)
    trousers: tuple[float, float, float] = (0.15, 0.15, 0.18)
    shoes: tuple[float, float, float] = (0.05, 0.05, 0.05)

    def __post_init__(self):
        for name in ("skin", "shirt", "trousers", "shoes"):
            value = getattr(self, name)
            try:
                colour = tuple(float(v) for v in value)
            except (TypeError, ValueError):
                colour = ()
            if len(colour) != 3 or not all(0.0 <= v <= 1.0 for v in colour):
                raise UserError(f"Looks.{name} must be three numbers in [0, 1] (linear RGB), got {value!r}")
            object.__setattr__(self, name, colour)


@dataclass(frozen=True)
class Body:
    """A body in its bind pose with what a skin needs.

    Attributes:
        mesh: the body in its object frame (feet on z = 0, facing +x), every face of class `PERSON`.
        joints_at: (J, 3) float64 bind-pose position of every joint of `JOINTS`.
        joints: (V, 4) int64 joint indices of each vertex's influences; weights: (V, 4) float64, sum 1.
        height, build: as given; thigh, shin: bone lengths hip-knee and knee-ankle, metres; ankle: the
            ankle's height above the sole; upper_arm, forearm: shoulder-elbow and elbow-hand centre.
    """

    mesh: Mesh
    joints_at: torch.Tensor
    joints: torch.Tensor
    weights: torch.Tensor
    height: float
    build: float

    @property
    def thigh(self) -> float:
        return float(self.joints_at[_J["hip_l"], 2] - self.joints_at[_J["knee_l"], 2])

    @property
    def shin(self) -> float:
        return float(self.joints_at[_J["knee_l"], 2] - self.joints_at[_J["ankle_l"], 2])

    @property
    def ankle(self) -> float:
        return float(self.joints_at[_J["ankle_l"], 2])

    @property
    def upper_arm(self) -> float:
        return float(self.joints_at[_J["shoulder_l"], 2] - self.joints_at[_J["elbow_l"], 2])

    @property
    def forearm(self) -> float:
        return float(self.joints_at[_J["elbow_l"], 2]) - 0.45 * self.height


def _tube(centres, radii, influences, colours) -> tuple[Mesh, torch.Tensor, torch.Tensor]:
    """A closed tube through horizontal elliptic rings (top to bottom), capped at both ends.

    Args:
        centres: (R, 3) ring centres, z decreasing; radii: (R, 2) semi-axes along x and y.
        influences: R pairs ((joint a, joint b), weight of a) per ring.
        colours: (R, 3) colour of each ring.

    Returns:
        The mesh (uv in metres: around the ring, down the tube), joints (V, 4) and weights (V, 4).
    """
    c = torch.as_tensor(centres, dtype=torch.float64)
    r = torch.as_tensor(radii, dtype=torch.float64)
    rings, n = c.shape[0], _SIDES
    angle = torch.arange(n + 1, dtype=torch.float64) * (2 * math.pi / n)
    angle[-1] = 0.0  # the seam vertex twice, bit-identical, with its own uv
    ring = torch.stack((torch.cos(angle), torch.sin(angle), torch.zeros_like(angle)), 1)  # (n+1, 3)
    verts = c[:, None] + ring[None] * torch.cat((r, torch.zeros(rings, 1, dtype=torch.float64)), 1)[:, None]
    around = torch.arange(n + 1, dtype=torch.float64) * (2 * math.pi / n) * r.mean(1, keepdim=True)
    down = torch.cat((torch.zeros(1, dtype=torch.float64), (c[1:] - c[:-1]).norm(dim=1).cumsum(0)))
    uv = torch.stack((around, down[:, None].expand(-1, n + 1)), -1).reshape(-1, 2)
    verts = torch.cat((verts.reshape(-1, 3), c[[0, -1]]))
    uv = torch.cat((uv, torch.zeros(2, 2, dtype=torch.float64)))
    idx = torch.arange(rings * (n + 1)).view(rings, n + 1)
    up, lo = idx[:-1, :-1].reshape(-1), idx[1:, :-1].reshape(-1)  # quad corners k on upper, lower rings
    top, bottom = rings * (n + 1), rings * (n + 1) + 1
    k = torch.arange(n)
    faces = torch.cat(
        (
            torch.stack((lo, lo + 1, up + 1), 1),
            torch.stack((lo, up + 1, up), 1),
            torch.stack((torch.full_like(k, top), idx[0, k], idx[0, k + 1]), 1),
            torch.stack((torch.full_like(k, bottom), idx[-1, k + 1], idx[-1, k]), 1),
        )
    )
    per_ring_j = torch.tensor([[a, b, 0, 0] for (a, b), _ in influences], dtype=torch.int64)
    per_ring_w = torch.tensor([[w, 1.0 - w, 0.0, 0.0] for _, w in influences], dtype=torch.float64)
    ends = [0, rings - 1]
    joints = torch.cat((per_ring_j.repeat_interleave(n + 1, 0), per_ring_j[ends]))
    weights = torch.cat((per_ring_w.repeat_interleave(n + 1, 0), per_ring_w[ends]))
    colour = torch.as_tensor(colours, dtype=torch.float64)
    colour = torch.cat((colour.repeat_interleave(n + 1, 0), colour[ends]))
    mesh = Mesh(verts, faces, uv, int(BODY_MATERIAL), vertex_colour=colour)
    return mesh, joints, weights


def _rigid(mesh: Mesh, joint: int, colour) -> tuple[Mesh, torch.Tensor, torch.Tensor]:
    """A part bound to one joint with weight 1, in one colour."""
    v = mesh.verts.shape[0]
    joints = torch.zeros(v, 4, dtype=torch.int64)
    joints[:, 0] = joint
    weights = torch.zeros(v, 4, dtype=torch.float64)
    weights[:, 0] = 1.0
    colour = torch.tensor(colour, dtype=torch.float64).expand(v, 3)
    return Mesh(mesh.verts, mesh.faces, mesh.uv, int(BODY_MATERIAL), vertex_colour=colour), joints, weights


@memoize(maxsize=64)
def body(height: float = 1.75, build: float = 1.0, looks: Looks | None = None) -> Body:
    """A standing body, `height` metres tall, facing +x, feet on z = 0, centred on the z axis.

    Its box: x from -0.085 H · build (the back of the chest) to 0.112 H (the toes; the chest's front
    where build > 1.3), y within ±0.17 H · build, z from 0 to H (the top of the head). 13
    joints (`JOINTS`); 7 tubes (the torso in two, neck, arms, legs), the head, two hands and two feet;
    every face class PERSON, material `BODY_MATERIAL`, coloured by `looks`.

    Memoized: bodies are shared, do not modify their tensors.

    Args:
        height: standing height H, metres, in [0.5, 2.5].
        build: width factor, in [0.6, 1.6] (1: an average adult).
        looks: the colours (default `Looks()`).
    """
    if not (isinstance(height, int | float) and 0.5 <= height <= 2.5):
        raise UserError(f"height must be a number of metres in [0.5, 2.5], got {height!r}")
    if not (isinstance(build, int | float) and 0.6 <= build <= 1.6):
        raise UserError(f"build must be a number in [0.6, 1.6] (1: average), got {build!r}")
    looks = Looks() if looks is None else looks
    h, b = float(height), float(build)
    hip_y, shoulder_y = 0.055 * h * b, 0.13 * h * b + 0.01 * h
    at = torch.tensor(
        [
            [0, 0, 0.53], [0, 0, 0.72], [0, 0, 0.83],
            [0, shoulder_y / h, 0.818], [0, shoulder_y / h, 0.63],
            [0, -shoulder_y / h, 0.818], [0, -shoulder_y / h, 0.63],
            [0, hip_y / h, 0.53], [0, hip_y / h, 0.285], [0, hip_y / h, 0.039],
            [0, -hip_y / h, 0.53], [0, -hip_y / h, 0.285], [0, -hip_y / h, 0.039],
        ],
        dtype=torch.float64,
    ) * h  # fmt: skip
    parts = []
    skin, shirt, trousers = looks.skin, looks.shirt, looks.trousers
    for side in (1.0, -1.0):
        hip, knee, ankle = (_J[f"{j}_{'l' if side > 0 else 'r'}"] for j in ("hip", "knee", "ankle"))
        shoulder, elbow = (_J[f"{j}_{'l' if side > 0 else 'r'}"] for j in ("shoulder", "elbow"))
        y = side * hip_y
        zs = [0.56, 0.53, 0.42, 0.315, 0.285, 0.255, 0.16, 0.045]
        rs = [0.05, 0.048, 0.04, 0.032, 0.03, 0.03, 0.026, 0.021]
        blend = [((0, hip), 1.0), ((hip, 0), 0.6), ((hip, knee), 1.0), ((hip, knee), 0.8), ((hip, knee), 0.5),
                 ((knee, hip), 0.8), ((knee, hip), 1.0), ((knee, hip), 1.0)]  # fmt: skip
        parts.append(
            _tube([(0, y, z * h) for z in zs], [(r * h * b, r * h * b) for r in rs], blend, [trousers] * 8)
        )
        y = side * shoulder_y
        zs = [0.83, 0.80, 0.72, 0.655, 0.63, 0.605, 0.54, 0.49]
        rs = [0.028, 0.027, 0.024, 0.021, 0.02, 0.019, 0.017, 0.015]
        blend = [((1, shoulder), 1.0), ((shoulder, 1), 0.7), ((shoulder, elbow), 1.0),
                 ((shoulder, elbow), 0.8), ((shoulder, elbow), 0.5), ((elbow, shoulder), 0.8),
                 ((elbow, shoulder), 1.0), ((elbow, shoulder), 1.0)]  # fmt: skip
        colours = [shirt] * 6 + [skin] * 2
        parts.append(_tube([(0, y, z * h) for z in zs], [(r * h * b, r * h * b) for r in rs], blend, colours))
        hand = spheroid((0.0, y, 0.45 * h), (0.018 * h * b, 0.012 * h * b, 0.04 * h), 3, 6)
        parts.append(_rigid(hand, elbow, skin))
        foot = box((0.036 * h, side * hip_y, 0.024 * h), (0.152 * h, 0.055 * h * b, 0.048 * h))
        parts.append(_rigid(foot, ankle, looks.shoes))
    zs, rx, ry = [0.6, 0.56, 0.5, 0.47], [0.075, 0.08, 0.078, 0.06], [0.1, 0.105, 0.1, 0.05]
    parts.append(
        _tube([(0, 0, z * h) for z in zs], [(a * h * b, c * h * b) for a, c in zip(rx, ry, strict=True)],
              [((0, 1), 1.0)] * 4, [trousers] * 4)
    )  # fmt: skip
    zs, rx = [0.83, 0.815, 0.78, 0.70, 0.63, 0.58], [0.05, 0.075, 0.085, 0.08, 0.072, 0.075]
    ry = [0.06, 0.125, 0.13, 0.115, 0.1, 0.102]
    blend = [((1, 0), 1.0)] * 4 + [((1, 0), 0.5), ((0, 1), 1.0)]
    parts.append(
        _tube([(0, 0, z * h) for z in zs], [(a * h * b, c * h * b) for a, c in zip(rx, ry, strict=True)],
              blend, [shirt] * 6)
    )  # fmt: skip
    neck = [((2, 1), 1.0), ((2, 1), 0.5), ((1, 2), 1.0)]
    parts.append(
        _tube([(0, 0, z * h) for z in (0.885, 0.845, 0.80)], [(0.026 * h * b,) * 2] * 3, neck, [skin] * 3)
    )
    head = spheroid((0.008 * h, 0.0, 0.935 * h), (0.06 * h, 0.05 * h, 0.065 * h), 5, 10)
    parts.append(_rigid(head, _J["head"], skin))
    mesh = Mesh.concatenate([m for m, _, _ in parts]).labelled(SemanticClass.PERSON)
    joints = torch.cat([j for _, j, _ in parts])
    weights = torch.cat([w for _, _, w in parts])
    return Body(mesh, at, joints, weights, h, b)


def two_link(upper: float, lower: float, reach: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Angles of a two-bone chain (a leg, an arm) reaching a target in its plane, the middle joint bending
    the lower bone backwards (a knee; an elbow seen from the front of a mirrored plane).

    Args:
        upper, lower: bone lengths, metres.
        reach: (N, 2) target (forward, down) from the chain's root, metres; beyond the reach of the
            straight chain it is pulled in to 0.9999 of it.

    Returns:
        upper_deg (N,): the upper bone's angle forward of straight down; bend_deg (N,): the middle joint's
        bend (0: straight), so the lower bone points upper_deg - bend_deg forward of down.
    """
    forward, down = reach[:, 0], reach[:, 1]
    distance = torch.hypot(forward, down).clamp(abs(upper - lower) + 1e-6, 0.9999 * (upper + lower))
    to_target = torch.atan2(forward, down)
    inner = torch.acos(((upper**2 + distance**2 - lower**2) / (2 * upper * distance)).clamp(-1.0, 1.0))
    knee = torch.acos(((upper**2 + lower**2 - distance**2) / (2 * upper * lower)).clamp(-1.0, 1.0))
    return torch.rad2deg(to_target + inner), torch.rad2deg(math.pi - knee)
