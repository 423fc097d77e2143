"""Cyclists: a bicycle and its rider as one skinned object, riding a straight line at a constant speed.

The bicycle (class BICYCLE) faces +x with its bottom bracket above the object's origin: wheels of
radius `WHEEL_RADIUS` (0.34 m, a 700C wheel with its tyre) whose axles stand 0.41 m behind and 0.60 m
ahead of the bottom bracket (0.27 m up), cranks of `CRANK` (0.17 m), a frame of tubes from the bottom
bracket to the saddle and to the head of the fork, a stem and a handlebar where the rider's hands are.
Its parts are bound alone (weight 1) to their joints, so they move rigidly: the frame (the root), the
rear and the front wheel (spinning at speed / radius about their axles), the crank with the
chainring (turning once per `gear` wheel turns: chainring / sprocket teeth) and the two pedals (kept
level on the crank). Joints, in this order: frame, wheel_rear, wheel_front, crank, pedal_l, pedal_r,
then the rider's 13 (`torchflow.scene.builders.body.JOINTS`, the pelvis's parent the frame).

The rider (class RIDER; its body as `body.body`) sits with the hips on the saddle, the saddle placed
behind the bottom bracket along a 73° seat tube so that the leg reaches the lowest pedal with 96 % of
its length, the torso leaning forward `LEAN_DEG`, the head raised to look ahead and the hands on the
handlebar. The legs follow the pedals by two-link inverse kinematics (the ball of each foot on its
pedal, the foot level), keyed `KEYS_PER_TURN` times per crank turn; the wheels and cranks turn at a
constant rate, keyed 8 times per turn (slerp about one axis is then exact). The animation loops over
the least whole numbers of crank and wheel turns that meet (4 crank and 11 wheel turns for 44 / 16).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from torchflow.arguments import check_seed
from torchflow.caches import memoize
from torchflow.errors import UserError
from torchflow.scene import transforms
from torchflow.scene.builders.body import BODY_MATERIAL, JOINTS, PARENTS, body, two_link
from torchflow.scene.builders.people import SHIRTS, cubic_channels, random_looks
from torchflow.scene.classes import SemanticClass
from torchflow.scene.mesh import Mesh
from torchflow.scene.primitives import box, prism
from torchflow.scene.scene import SceneObject
from torchflow.scene.skinning import Channel, Skin
from torchflow.scene.trajectory import ConstantVelocity

__all__ = ["BIKE_JOINTS", "CRANK", "CYCLING_SPEEDS", "KEYS_PER_TURN", "LEAN_DEG", "WHEEL_RADIUS", "cyclist"]

WHEEL_RADIUS = 0.34
CRANK = 0.17
LEAN_DEG = 40.0
KEYS_PER_TURN = 24
CYCLING_SPEEDS = (1.0, 12.0)
"""The riding speeds accepted, m/s."""
BIKE_JOINTS = ("frame", "wheel_rear", "wheel_front", "crank", "pedal_l", "pedal_r")
_BB = (0.0, 0.0, 0.27)
_REAR, _FRONT = (-0.41, 0.0, WHEEL_RADIUS), (0.60, 0.0, WHEEL_RADIUS)
_B = len(BIKE_JOINTS)
_R = {name: _B + k for k, name in enumerate(JOINTS)}  # the rider's joints in the skin
_DARK, _METAL = (0.04, 0.04, 0.045), (0.55, 0.55, 0.57)
_LEAN_R = transforms.rotation_zyx(0.0, -LEAN_DEG, 0.0)  # R_y(+lean): the torso's top forward


def _v(x: float, y: float, z: float) -> torch.Tensor:
    return torch.tensor([x, y, z], dtype=torch.float64)


def _coloured(mesh: Mesh, colour) -> Mesh:
    colours = torch.tensor(colour, dtype=torch.float64).expand(mesh.verts.shape[0], 3)
    return Mesh(mesh.verts, mesh.faces, mesh.uv, int(BODY_MATERIAL), mesh.face_solid, vertex_colour=colours)


def _rod(p0, p1, width: float, colour) -> Mesh:
    """A square bar `width` across from point p0 to p1 (a tube of the frame, a spoke)."""
    p0, p1 = torch.as_tensor(p0, dtype=torch.float64), torch.as_tensor(p1, dtype=torch.float64)
    length = float((p1 - p0).norm())
    d = (p1 - p0) / length
    a = torch.tensor([0.0, 1.0, 0.0] if abs(float(d[1])) < 0.9 else [1.0, 0.0, 0.0], dtype=torch.float64)
    e1 = torch.linalg.cross(a, d)
    e1 = e1 / e1.norm()
    rotation = torch.stack((e1, torch.linalg.cross(d, e1), d), 1)
    bar = box((0.0, 0.0, length / 2), (width, width, length))
    return _coloured(bar.transformed(transforms.rigid(rotation, p0)), colour)


def _wheel(centre, spokes: int = 4) -> Mesh:
    """A wheel about `centre` with its axis along y: a tyre whose outside lies at `WHEEL_RADIUS` (16
    sides, 4 cm across), a hub and `spokes` spokes."""
    c = torch.as_tensor(centre, dtype=torch.float64)
    sides, half = 16, 0.02
    angle = torch.arange(sides, dtype=torch.float64) * (2 * math.pi / sides)
    radial = torch.stack((torch.cos(angle), torch.zeros_like(angle), torch.sin(angle)), 1)
    # outer and inner rings at both sides (y = ±half): a closed annulus, 8·sides triangles
    rings = [c + radial * r + torch.tensor([0.0, y, 0.0], dtype=torch.float64)
             for r, y in ((WHEEL_RADIUS, half), (WHEEL_RADIUS, -half), (WHEEL_RADIUS - 0.04, -half),
                          (WHEEL_RADIUS - 0.04, half))]  # fmt: skip
    verts = torch.cat(rings)
    k, k1 = torch.arange(sides), (torch.arange(sides) + 1) % sides
    quads = [
        (a * sides + k, a * sides + k1, b * sides + k1, b * sides + k)
        for a, b in ((0, 1), (1, 2), (2, 3), (3, 0))
    ]
    faces = torch.cat(
        [torch.cat((torch.stack((p, q, r), 1), torch.stack((p, r, s), 1))) for p, q, r, s in quads]
    )
    # orient every face away from the tyre's core circle
    centroid = verts[faces].mean(1)
    core = c + (centroid - c) * torch.tensor([1.0, 0.0, 1.0], dtype=torch.float64)
    core = c + (core - c) / (core - c).norm(dim=1, keepdim=True) * (WHEEL_RADIUS - 0.02)
    normal = torch.linalg.cross(
        verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]]
    )
    flip = (normal * (centroid - core)).sum(1) < 0
    faces = torch.where(flip[:, None], faces[:, [0, 2, 1]], faces)
    tyre = _coloured(Mesh(verts, faces, face_solid=torch.zeros(faces.shape[0], dtype=torch.int64)), _DARK)
    parts = [tyre, _coloured(prism(c, 0.04, 0.06, 8), _METAL)]
    for s in range(spokes):
        a = math.pi * s / spokes
        tip = torch.tensor([math.cos(a), 0.0, math.sin(a)], dtype=torch.float64) * (WHEEL_RADIUS - 0.04)
        parts.append(_rod(c - tip, c + tip, 0.008, _METAL))
    return Mesh.concatenate(parts)


def _bound(mesh: Mesh, joint: int) -> tuple[Mesh, torch.Tensor, torch.Tensor]:
    v = mesh.verts.shape[0]
    joints = torch.zeros(v, 4, dtype=torch.int64)
    joints[:, 0] = joint
    weights = torch.zeros(v, 4, dtype=torch.float64)
    weights[:, 0] = 1.0
    return mesh.labelled(SemanticClass.BICYCLE), joints, weights


def _axis_y(angle_rad: torch.Tensor) -> torch.Tensor:
    half = angle_rad / 2
    zero = torch.zeros_like(half)
    return torch.stack((zero, torch.sin(half), zero, torch.cos(half)), -1)


def _seat(leg: float, ankle_of) -> torch.Tensor:
    """(3,) the hips' point on the saddle: behind the bottom bracket along a 73° seat tube, where the
    farthest ankle position over a crank turn is 0.96 · `leg` away."""
    direction = torch.tensor(
        [-math.cos(math.radians(73.0)), 0.0, math.sin(math.radians(73.0))], dtype=torch.float64
    )
    ankles = ankle_of(torch.linspace(0.0, 2 * math.pi, 97, dtype=torch.float64))  # (N, 3)
    low, high = 0.0, 2.0 * leg
    for _ in range(60):  # bisection on the distance along the seat tube
        mid = (low + high) / 2
        hip = torch.tensor(_BB, dtype=torch.float64) + mid * direction
        low, high = (mid, high) if float((ankles - hip).norm(dim=1).max()) < 0.96 * leg else (low, mid)
    return torch.tensor(_BB, dtype=torch.float64) + low * direction


class _Rig(NamedTuple):
    """What a cyclist of one seed is, whatever its speed: the skin's mesh, influences and rest pose, the
    hips' point and the ankle's place on the pedal (ball, height)."""

    mesh: Mesh
    joints: torch.Tensor
    weights: torch.Tensor
    parents: torch.Tensor
    local: torch.Tensor
    rotation: torch.Tensor
    inverse_bind: torch.Tensor
    hip: torch.Tensor
    ball: float
    ankle_h: float
    thigh: float
    shin: float


def _ankle_of(angle: torch.Tensor, ball: float, ankle_h: float) -> torch.Tensor:
    """(N, 3) the right ankle at crank angles `angle` (0: the right crank forward), `ball` behind and
    `ankle_h` above the pedal's axle."""
    spindle = torch.tensor(_BB, dtype=torch.float64) + CRANK * torch.stack(
        (torch.cos(angle), 0 * angle, -torch.sin(angle)), -1
    )
    return spindle + torch.tensor([-ball, 0.0, ankle_h], dtype=torch.float64)


@memoize(maxsize=32)
def _rig(seed: int) -> _Rig:
    height, build, looks = random_looks(seed)
    rider = body(height, build, looks)
    at = rider.joints_at
    frame_colour = SHIRTS[(seed * 7 + 3) % len(SHIRTS)]
    foot_y = float(at[_R["ankle_l"] - _B, 1])
    ball, ankle_h = 0.07 * height, rider.ankle + 0.012  # the ankle behind and above the pedal's axle
    bb = torch.tensor(_BB, dtype=torch.float64)

    leg = rider.thigh + rider.shin
    hip = _seat(leg, lambda angle: _ankle_of(angle, ball, ankle_h))
    lean, lean_r = math.radians(LEAN_DEG), _LEAN_R
    shoulder_l = hip + lean_r @ (at[_R["shoulder_l"] - _B] - at[0])
    arm = rider.upper_arm + rider.forearm
    down_forward = torch.tensor(
        [math.sin(math.radians(65.0)), 0.0, -math.cos(math.radians(65.0))], dtype=torch.float64
    )
    grip = shoulder_l + 0.93 * arm * down_forward  # the left hand; the right mirrored in y
    stem = grip * torch.tensor([1.0, 0.0, 1.0], dtype=torch.float64) - torch.tensor(
        [0.06, 0.0, 0.05], dtype=torch.float64
    )
    saddle = hip - _v(0, 0, 0.05)
    front, rear = torch.tensor(_FRONT, dtype=torch.float64), torch.tensor(_REAR, dtype=torch.float64)
    head_low = stem + 0.3 * (front - stem)
    frame = Mesh.concatenate(
        [_rod(a, b, 0.035, frame_colour) for a, b in ((bb, saddle), (saddle, stem), (bb, head_low))]
        + [_rod(bb + _v(0, y, 0), rear + _v(0, y, 0), 0.02, frame_colour) for y in (0.05, -0.05)]
        + [_rod(saddle, rear + _v(0, y, 0), 0.018, frame_colour) for y in (0.05, -0.05)]
        + [_rod(stem, front + _v(0, y, 0), 0.025, _METAL) for y in (0.045, -0.045)]
        + [_rod(stem, grip * _v(1, 0, 1), 0.03, _METAL), _rod(grip, grip * _v(1, -1, 1), 0.025, _DARK)]
        + [_coloured(box(saddle + _v(0, 0, 0.025), (0.26, 0.12, 0.05)), _DARK)]
    )
    arms = [
        _rod(bb + _v(0, y, 0), bb + _v(x, y, 0), 0.025, _METAL)
        for x, y in ((CRANK, -foot_y), (-CRANK, foot_y))
    ]
    crank = Mesh.concatenate([_coloured(prism(bb - _v(0, foot_y - 0.01, 0), 0.1, 0.01, 16), _METAL), *arms])
    pedal_at = [bb + _v(-CRANK, foot_y, 0), bb + _v(CRANK, -foot_y, 0)]
    parts = [_bound(frame, 0), _bound(_wheel(rear), 1), _bound(_wheel(front), 2), _bound(crank, 3)]
    parts += [_bound(_coloured(box(p, (0.1, 0.09, 0.02)), _DARK), 4 + k) for k, p in enumerate(pedal_at)]
    mesh_parts = [m for m, _, _ in parts] + [rider.mesh.labelled(SemanticClass.RIDER)]
    joints = torch.cat([j for _, j, _ in parts] + [rider.joints + _B])
    weights = torch.cat([w for _, _, w in parts] + [rider.weights])
    # rest pose: the bicycle's joints at their places, the rider seated and leaning, arms to the grips
    bind = torch.cat((torch.stack([torch.zeros(3, dtype=torch.float64), rear, front, bb, *pedal_at]), at))
    parents = torch.tensor([-1, 0, 0, 0, 3, 3] + [0 if p < 0 else p + _B for p in PARENTS])
    local = bind - torch.where(parents[:, None] >= 0, bind[parents.clamp(min=0)], torch.zeros_like(bind))
    local[_R["pelvis"]] = hip
    rotation = torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=torch.float64).repeat(len(parents), 1)
    rotation[_R["pelvis"]] = _axis_y(torch.tensor(lean))
    rotation[_R["head"]] = _axis_y(torch.tensor(-0.8 * lean))
    for side in ("l", "r"):  # the arm in the chest's (leaning) frame: elbow bent backwards, hand on the grip
        shoulder = hip + lean_r @ (at[_R[f"shoulder_{side}"] - _B] - at[0])
        target = lean_r.T @ (grip * _v(1, 1 if side == "l" else -1, 1) - shoulder)
        upper, bend = two_link(rider.upper_arm, rider.forearm, torch.stack((-target[0], -target[2]))[None])
        rotation[_R[f"shoulder_{side}"]] = _axis_y(torch.deg2rad(upper[0]))
        rotation[_R[f"elbow_{side}"]] = _axis_y(torch.deg2rad(-bend[0]))
    inverse_bind = torch.eye(4, dtype=torch.float64).repeat(len(parents), 1, 1)
    inverse_bind[:, :3, 3] = -bind
    mesh = Mesh.concatenate(mesh_parts)
    return _Rig(mesh, joints, weights, parents, local, rotation, inverse_bind, hip, ball, ankle_h,
                rider.thigh, rider.shin)  # fmt: skip


def cyclist(
    name: str,
    object_id: int,
    start,
    heading_deg: float = 0.0,
    speed: float = 5.0,
    *,
    gear: tuple[int, int] = (44, 16),
    seed: int = 0,
    phase: float = 0.0,
) -> SceneObject:
    """A rider on a bicycle from `start` along `heading_deg` at `speed` m/s (see the module docstring).

    Args:
        name, object_id: the `SceneObject`'s.
        start: (3,) world position of the point under the bottom bracket at t = 0 (z: the ground).
        heading_deg: riding direction, degrees left of the world x axis.
        speed: in `CYCLING_SPEEDS`, m/s; the wheels turn at speed / WHEEL_RADIUS rad/s.
        gear: (chainring, sprocket) teeth, positive ints: the crank turns sprocket / chainring times per
            wheel turn.
        seed: draws the rider (`people.random_looks`) and the frame's colour (from `people.SHIRTS`).
        phase: the crank's angle at t = 0 as a fraction of a turn, in [0, 1).
    """
    check_seed(seed)
    low, high = CYCLING_SPEEDS
    if not (isinstance(speed, int | float) and low <= speed <= high):
        raise UserError(f"speed must be a riding speed in [{low}, {high}] m/s, got {speed!r}")
    if not (
        isinstance(gear, tuple | list)
        and len(gear) == 2
        and all(isinstance(g, int) and not isinstance(g, bool) and g > 0 for g in gear)
    ):
        raise UserError(f"gear must be (chainring, sprocket) teeth, two positive ints, got {gear!r}")
    if not (isinstance(phase, int | float) and 0.0 <= phase < 1.0):
        raise UserError(f"phase must be a fraction of a crank turn in [0, 1), got {phase!r}")
    rig = _rig(seed)
    hip, lean_r, lean = rig.hip, _LEAN_R, math.radians(LEAN_DEG)
    chainring, sprocket = gear
    common = math.gcd(chainring, sprocket)
    crank_turns, wheel_turns = sprocket // common, chainring // common  # per loop
    period = wheel_turns * 2 * math.pi * WHEEL_RADIUS / speed

    def legs(fraction):  # fraction of the loop -> the legs' rotations
        crank_angle = 2 * math.pi * crank_turns * fraction
        pose = {}
        for side, offset in (("r", 0.0), ("l", math.pi)):
            ankle = _ankle_of(crank_angle + offset, rig.ball, rig.ankle_h) - hip
            in_pelvis = ankle @ lean_r  # (N, 3) in the leaning pelvis's frame
            upper, bend = two_link(rig.thigh, rig.shin, torch.stack((in_pelvis[:, 0], -in_pelvis[:, 2]), 1))
            upper, bend = torch.deg2rad(upper), torch.deg2rad(bend)
            pose[(_R[f"hip_{side}"], "rotation")] = _axis_y(-upper)
            pose[(_R[f"knee_{side}"], "rotation")] = _axis_y(bend)
            pose[(_R[f"ankle_{side}"], "rotation")] = _axis_y(upper - bend - lean)  # the foot level
        return pose

    channels = cubic_channels(legs, period, KEYS_PER_TURN * crank_turns)
    for joint, turns in (
        (1, wheel_turns),
        (2, wheel_turns),
        (3, crank_turns),
        (4, -crank_turns),
        (5, -crank_turns),
    ):
        keys = 8 * crank_turns if joint >= 3 else 8 * wheel_turns
        fraction = torch.arange(keys + 1, dtype=torch.float64) / keys
        channels.append(
            Channel(joint, "rotation", fraction * period, _axis_y(2 * math.pi * turns * fraction))
        )
    ones = torch.ones(len(rig.parents), 3, dtype=torch.float64)
    skin = Skin(rig.parents, rig.local, rig.rotation, ones, rig.inverse_bind, rig.joints, rig.weights,
                channels, offset_s=phase * period / crank_turns, name=name)  # fmt: skip
    heading = math.radians(heading_deg)
    velocity = (speed * math.cos(heading), speed * math.sin(heading), 0.0)
    return SceneObject(name, rig.mesh, object_id, ConstantVelocity(start, velocity, heading_deg), skin)
