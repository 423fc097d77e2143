"""Pedestrians: a skinned body (`torchflow.scene.builders.body`) walking a straight line at a constant
speed, its walking cycle a looping `torchflow.scene.skinning.Skin`.

The walking model. Stride length λ (one foot's step forward and the other's: the distance the body
covers in one cycle) follows R. McN. Alexander's relation between stride, speed and hip height h in
walking and running animals ("Estimates of speeds of dinosaurs", Nature 261, 129-130, 1976):
λ = 2.3 h (v² / (g h))^0.3; the cadence is v / λ cycles per second (for h = 0.93 m at 1.4 m/s: a
1.34 m stride, 2.1 steps per second, as measured for adults). Each foot is on the ground for
`DUTY` = 60 % of the cycle (walking's stance fraction), and there it stays still in the world: in the
object frame, which moves at v, it slides back at -v from 0.3 λ ahead of the hip to 0.3 λ behind. In
swing it rises up to 5 % of the height and comes forward on a cosine ease. The pelvis rides over the
stance leg, lowest in double support and highest at mid-stance (two bobs a cycle), low enough that
each stance leg reaches its foot with a bent knee; the hips, knees and ankles follow by two-link
inverse kinematics (`two_link`) with the feet kept flat. The arms swing in counter-phase to the legs
(the left arm forward when the right leg is), by 4° + 12° per m/s forward and back at the shoulder,
with the elbow bending 15-30°. The cycle is keyed `KEYS` times (LINEAR channels, slerp between keys).
"""

from __future__ import annotations

import math

import torch

from torchflow.arguments import check_seed
from torchflow.errors import UserError
from torchflow.scene.builders.body import JOINTS, PARENTS, Body, Looks, body, two_link
from torchflow.scene.classes import SemanticClass
from torchflow.scene.scene import SceneObject
from torchflow.scene.skinning import Channel, Skin
from torchflow.scene.trajectory import ConstantVelocity, Static

__all__ = [
    "DUTY",
    "KEYS",
    "SHIRTS",
    "SKIN_TONES",
    "TROUSERS",
    "WALKING_SPEEDS",
    "cadence",
    "cubic_channels",
    "pedestrian",
    "random_looks",
    "skin_of",
    "stride_length",
    "walk_channels",
]

GRAVITY = 9.81
DUTY = 0.6
"""The fraction of the walking cycle each foot stands on the ground."""
KEYS = 40
"""Keys per walking cycle (every toe-off and heel strike falls on a key: 40 · DUTY and 40 / 2 are whole)."""
WALKING_SPEEDS = (0.3, 2.2)
"""The walking speeds the model accepts, m/s (0 stands still): beyond ~2.2 m/s adults run."""
SKIN_TONES = ((0.62, 0.44, 0.34), (0.5, 0.33, 0.23), (0.33, 0.2, 0.13), (0.18, 0.11, 0.07), (0.7, 0.55, 0.45))
SHIRTS = (
    (0.55, 0.08, 0.07), (0.1, 0.2, 0.5), (0.8, 0.8, 0.78), (0.08, 0.35, 0.15), (0.85, 0.6, 0.1),
    (0.35, 0.1, 0.4), (0.12, 0.12, 0.13), (0.6, 0.35, 0.2),
)  # fmt: skip
TROUSERS = ((0.1, 0.12, 0.25), (0.12, 0.12, 0.12), (0.35, 0.3, 0.22), (0.2, 0.25, 0.3), (0.5, 0.48, 0.45))
_SHOES = ((0.04, 0.04, 0.04), (0.6, 0.6, 0.6), (0.3, 0.18, 0.1))
_J = {name: k for k, name in enumerate(JOINTS)}


def stride_length(speed: float, hip_height: float) -> float:
    """Stride length in metres at `speed` m/s for a hip height in metres: Alexander's (1976)
    λ = 2.3 h (v² / (g h))^0.3 (see the module docstring)."""
    return 2.3 * hip_height * (speed**2 / (GRAVITY * hip_height)) ** 0.3


def cadence(speed: float, hip_height: float) -> float:
    """Walking cycles (strides) per second at `speed`: speed / stride_length (steps: twice that)."""
    return speed / stride_length(speed, hip_height)


def _axis_y(angle_deg: torch.Tensor) -> torch.Tensor:
    """(N, 4) quaternions (x, y, z, w) of rotations by `angle_deg` about +y (positive: +z towards +x)."""
    half = torch.deg2rad(angle_deg) / 2
    zero = torch.zeros_like(half)
    return torch.stack((zero, torch.sin(half), zero, torch.cos(half)), 1)


def _feet(phase: torch.Tensor, stride: float, lift: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Foot position (forward of the hip, height above the ground) in the object frame at each phase of
    a leg whose heel strikes at phase 0, the ankle's height not counted."""
    phase = torch.remainder(phase, 1.0)
    stance = phase < DUTY
    x_stance = stride * (DUTY / 2 - phase)
    swing = ((phase - DUTY) / (1 - DUTY)).clamp(0.0, 1.0)
    x_swing = stride * DUTY * (-0.5 + (1 - torch.cos(math.pi * swing)) / 2)
    x = torch.where(stance, x_stance, x_swing)
    z = torch.where(stance, torch.zeros_like(phase), lift * torch.sin(math.pi * swing))
    return x, z


def _pelvis_height(person: Body, stride: float, phase: torch.Tensor) -> torch.Tensor:
    """Pelvis height at each phase: highest (0.96 of the straight stance leg) at mid-stance, lowest in
    double support, as low as every stance foot needs to be reached with 0.97 of the leg
    (a knee never straight, where its angle would change fastest)."""
    leg, fine = person.thigh + person.shin, torch.linspace(0.0, 1.0, 401, dtype=torch.float64)
    shape = (1 - torch.cos(4 * math.pi * (fine - DUTY / 2))) / 2
    top = 0.96 * leg
    need = torch.zeros_like(fine)
    for offset in (0.0, 0.5):
        x, z = _feet(fine - offset, stride, 0.0)
        on_ground = torch.remainder(fine - offset, 1.0) < DUTY
        allowed = torch.sqrt(((0.97 * leg) ** 2 - x**2).clamp(min=0.0))
        need = torch.where(on_ground & (shape > 1e-3), torch.maximum(need, (top - allowed) / shape), need)
    bob = float(need.max().clamp(min=0.0))
    return person.ankle + top - bob * (1 - torch.cos(4 * math.pi * (phase - DUTY / 2))) / 2


def _walk_pose(person: Body, speed: float, phase: torch.Tensor) -> dict:
    """{(joint, path): (N, C) values} of the walking cycle at each phase (the left heel strikes at 0)."""
    hip_height = float(person.joints_at[_J["hip_l"], 2])
    stride = stride_length(speed, hip_height)
    pelvis = _pelvis_height(person, stride, phase)  # the hips hang off the pelvis at its height
    pose = {(_J["pelvis"], "translation"): torch.stack((0 * phase, 0 * phase, pelvis), 1)}
    for side, offset in (("l", 0.0), ("r", 0.5)):
        x, z = _feet(phase - offset, stride, 0.05 * person.height)
        upper, bend = two_link(person.thigh, person.shin, torch.stack((x, pelvis - (person.ankle + z)), 1))
        pose[(_J[f"hip_{side}"], "rotation")] = _axis_y(-upper)
        pose[(_J[f"knee_{side}"], "rotation")] = _axis_y(bend)
        pose[(_J[f"ankle_{side}"], "rotation")] = _axis_y(upper - bend)  # the foot kept flat
    swing = 4.0 + 12.0 * speed
    for side, sign in (("l", -1.0), ("r", 1.0)):
        forward = sign * swing * torch.cos(2 * math.pi * phase)  # the left arm back at the left heel strike
        pose[(_J[f"shoulder_{side}"], "rotation")] = _axis_y(-forward)
        pose[(_J[f"elbow_{side}"], "rotation")] = _axis_y(-(15.0 + 15.0 * (1 + forward / swing) / 2))
    return pose


def cubic_channels(pose, period: float, keys: int) -> list[Channel]:
    """CUBICSPLINE channels keying `pose(phase) -> {(joint, path): (N, C)}` at `keys` + 1 phases over one
    period (the last key equal to the first), with one-sided derivatives as in- and out-tangents, so
    that a kink (a foot leaving the ground) stays sharp and the smooth parts are followed to O(step^4).

    Args:
        pose: the cycle, a function of (N,) float64 phases in [0, 1] (periodic).
        period: seconds per cycle.
        keys: keys per cycle.
    """
    phase = torch.arange(keys + 1, dtype=torch.float64) / keys
    step = 1e-6
    now, before, after = pose(phase), pose(phase - step), pose(phase + step)
    channels = []
    for (joint, path), value in now.items():
        slope_in = (value - before[(joint, path)]) / (step * period)
        slope_out = (after[(joint, path)] - value) / (step * period)
        values = torch.stack((slope_in, value, slope_out), 1).contiguous()
        channels.append(Channel(joint, path, phase * period, values, "CUBICSPLINE"))
    return channels


def walk_channels(person: Body, speed: float) -> tuple[list[Channel], float]:
    """The walking cycle of `person` at `speed` m/s (in `WALKING_SPEEDS`): its channels over one cycle
    (`cubic_channels`, `KEYS` keys, the left heel striking at skin time 0, the right half a cycle later)
    and the period in seconds (stride_length / speed)."""
    low, high = WALKING_SPEEDS
    if not (isinstance(speed, int | float) and low <= speed <= high):
        raise UserError(f"speed must be a walking speed in [{low}, {high}] m/s, got {speed!r}")
    period = stride_length(speed, float(person.joints_at[_J["hip_l"], 2])) / speed
    return cubic_channels(lambda phase: _walk_pose(person, speed, phase), period, KEYS), period


def skin_of(person: Body, channels=(), *, offset_s: float = 0.0, name: str = "skin") -> Skin:
    """A `Skin` of `person` whose rest pose is its bind pose (joint translations from `joints_at`, no
    rotation), animated by `channels`, looping."""
    at = person.joints_at
    parents = torch.tensor(PARENTS)
    local = at - torch.where(parents[:, None] >= 0, at[parents.clamp(min=0)], torch.zeros_like(at))
    inverse_bind = torch.eye(4, dtype=torch.float64).repeat(len(JOINTS), 1, 1)
    inverse_bind[:, :3, 3] = -at
    rotation = torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=torch.float64).expand(len(JOINTS), 4)
    return Skin(parents, local, rotation, torch.ones(len(JOINTS), 3, dtype=torch.float64), inverse_bind,
                person.joints, person.weights, channels, offset_s=offset_s, name=name)  # fmt: skip


def random_looks(seed: int) -> tuple[float, float, Looks]:
    """(height, build, looks) drawn from `seed`: height 1.5-1.95 m, build 0.85-1.25, a skin tone, shirt,
    trousers and shoes from `SKIN_TONES`, `SHIRTS`, `TROUSERS` and three shoe colours."""
    check_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    u = torch.rand(6, generator=gen, dtype=torch.float64).tolist()

    def pick(options, x):
        return options[min(int(x * len(options)), len(options) - 1)]

    looks = Looks(pick(SKIN_TONES, u[2]), pick(SHIRTS, u[3]), pick(TROUSERS, u[4]), pick(_SHOES, u[5]))
    return 1.5 + 0.45 * u[0], 0.85 + 0.4 * u[1], looks


def pedestrian(
    name: str,
    object_id: int,
    start,
    heading_deg: float = 0.0,
    speed: float = 1.4,
    *,
    height: float | None = None,
    build: float | None = None,
    looks: Looks | None = None,
    seed: int = 0,
    phase: float = 0.0,
) -> SceneObject:
    """A person walking from `start` along `heading_deg` at `speed`, the walking cycle matched to the
    speed so that the stance foot stays still on the ground (z = start[2]).

    The body (`torchflow.scene.builders.body.body`): height, build and looks drawn from `seed`
    (`random_looks`) where not given; 13 joints (`body.JOINTS`); every face class PERSON. The object's
    frame is on the ground under the pelvis, x along the heading; its trajectory a `ConstantVelocity`
    (speed 0: a rigid person standing in the bind pose, `Static`, no deformation).

    Args:
        name, object_id: the `SceneObject`'s.
        start: (3,) world position at t = 0, metres (z: the ground's height).
        heading_deg: walking direction, degrees left of the world x axis.
        speed: 0 (standing) or a walking speed in `WALKING_SPEEDS`, m/s.
        height, build, looks: the body's (see `body.body`); None: drawn from `seed`.
        seed: the looks' seed.
        phase: where in its cycle the walk is at t = 0, a fraction in [0, 1).
    """
    drawn = random_looks(seed)
    height = drawn[0] if height is None else height
    build = drawn[1] if build is None else build
    person = body(height, build, drawn[2] if looks is None else looks)
    if not (isinstance(phase, int | float) and 0.0 <= phase < 1.0):
        raise UserError(f"phase must be a fraction of the walking cycle in [0, 1), got {phase!r}")
    if speed == 0:
        return SceneObject(name, person.mesh, object_id, Static(start, heading_deg))
    channels, period = walk_channels(person, speed)
    heading = math.radians(heading_deg)
    velocity = (speed * math.cos(heading), speed * math.sin(heading), 0.0)
    skin = skin_of(person, channels, offset_s=phase * period, name=name)
    mesh = person.mesh.labelled(SemanticClass.PERSON)
    return SceneObject(name, mesh, object_id, ConstantVelocity(start, velocity, heading_deg), skin)
