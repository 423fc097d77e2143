"""Rigid trajectories: `pose(t)` gives `world_T_object` (4, 4) float64 at time t in seconds.

Time is continuous: `pose(t)` takes any finite real t, so frame k of a scene at f frames per second is
t = k / f and any instant between two frames (a sub-frame sample of a motion-blurred image, a frame of
another frame rate) lies on the same path. A non-finite t is refused rather than turned into a NaN pose.
"""

from __future__ import annotations

import bisect
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from torchflow.errors import UserError
from torchflow.scene import transforms

__all__ = [
    "RIGID_TOLERANCE",
    "CameraAxes",
    "ConstantVelocity",
    "Keyframes",
    "OnboardCamera",
    "Static",
    "Trajectory",
    "check_time",
    "rigid_pose",
]


def _vector3(value, name: str) -> tuple[float, float, float]:
    values = tuple(float(v) for v in value)
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise UserError(f"{name} must be three finite numbers, got {value!r}")
    return values


def check_time(t) -> float:
    """t as a float number of seconds, or a UserError naming `t` when it is not a finite real number."""
    if isinstance(t, bool) or not isinstance(t, numbers.Real) or not math.isfinite(t):
        raise UserError(f"t must be a finite real number of seconds, got {t!r}")
    return float(t)


def _finite(value, name: str) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise UserError(f"{name} must be a finite number, got {value!r}")
    return value


RIGID_TOLERANCE = 1e-6
"""How far a pose's rotation may be from orthonormal (each entry of R^T R - I) and from det R = +1."""


def rigid_pose(value, name: str) -> torch.Tensor:
    """`value` as a (4, 4) float64 CPU tensor, after checking that it is a finite rigid transform.

    A rigid transform has an orthonormal rotation with determinant +1 (within `RIGID_TOLERANCE`) and the
    last row exactly (0, 0, 0, 1): no scale, shear, mirror or projection, which flow, inverses and slerp
    all assume.

    Args:
        value: a (4, 4) tensor or nested sequence.
        name: how errors name it, e.g. "Keyframes poses[2]".
    """
    pose = torch.as_tensor(value, dtype=torch.float64, device="cpu")
    if pose.shape != (4, 4):
        raise UserError(f"{name} must be a (4, 4) transform, got shape {tuple(pose.shape)}")
    if not bool(torch.isfinite(pose).all()):
        raise UserError(f"{name} must be finite, got {pose.tolist()}")
    if not torch.equal(pose[3], torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)):
        raise UserError(f"{name} must be rigid, with last row (0, 0, 0, 1), got {pose[3].tolist()}")
    rotation = pose[:3, :3]
    deviation = float((rotation.T @ rotation - torch.eye(3, dtype=torch.float64)).abs().max())
    if deviation > RIGID_TOLERANCE:
        raise UserError(
            f"{name} must be rigid, with an orthonormal rotation (no scale or shear): R^T R differs from "
            f"the identity by up to {deviation:.3g} (tolerance {RIGID_TOLERANCE:g}), R = {rotation.tolist()}"
        )
    determinant = float(torch.linalg.det(rotation))
    if abs(determinant - 1.0) > RIGID_TOLERANCE:
        raise UserError(
            f"{name} must be rigid, with a rotation of determinant +1 (no mirror), got {determinant:.6g}"
        )
    return pose


class Trajectory:
    """Base class: a rigid motion in the world frame."""

    moving: bool = True

    def pose(self, t: float) -> torch.Tensor:
        """world_T_object (4, 4) float64 at time t, any finite real number of seconds."""
        raise NotImplementedError

    def translated(self, offset) -> Trajectory:
        """The same motion shifted by a world-frame offset (3,)."""
        return _Translated(self, _vector3(offset, "offset"))


@dataclass(frozen=True)
class Static(Trajectory):
    """An object that does not move: position (3,) and yaw/pitch/roll in degrees."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    moving = False

    def __post_init__(self):
        object.__setattr__(self, "position", _vector3(self.position, "position"))
        for name in ("yaw_deg", "pitch_deg", "roll_deg"):
            _finite(getattr(self, name), name)

    def pose(self, t: float) -> torch.Tensor:
        check_time(t)
        return transforms.rigid(
            transforms.rotation_zyx(self.yaw_deg, self.pitch_deg, self.roll_deg), self.position
        )


@dataclass(frozen=True)
class ConstantVelocity(Trajectory):
    """Straight-line motion at constant velocity with a fixed heading.

    Attributes:
        start: (3,) world position at t = 0, metres.
        velocity: (3,) world velocity, m/s.
        yaw_deg: heading of the object's x axis, degrees left of the world x axis.
    """

    start: tuple[float, float, float]
    velocity: tuple[float, float, float]
    yaw_deg: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "start", _vector3(self.start, "start"))
        object.__setattr__(self, "velocity", _vector3(self.velocity, "velocity"))
        _finite(self.yaw_deg, "yaw_deg")

    @property
    def moving(self) -> bool:  # type: ignore[override]
        return any(v != 0 for v in self.velocity)

    def pose(self, t: float) -> torch.Tensor:
        t = check_time(t)
        position = [s + v * t for s, v in zip(self.start, self.velocity, strict=True)]
        return transforms.rigid(transforms.rotation_zyx(self.yaw_deg), position)


@dataclass(frozen=True)
class OnboardCamera(Trajectory):
    """A camera on a vehicle driving along a straight road, with a periodic yaw/pitch perturbation.

    The camera's pose is world_T_camera with OpenCV camera axes; at rest it looks along the heading.
    yaw(t) = yaw_amplitude_deg · sin(2π t / period_s),
    pitch(t) = pitch_amplitude_deg · sin(2π t / period_s + π/2).

    Attributes:
        start: (3,) camera centre at t = 0 (world, metres; z is the height above the road).
        speed: forward speed in m/s (>= 0).
        heading_deg: direction of travel, degrees left of the world x axis.
        yaw_amplitude_deg, pitch_amplitude_deg: perturbation amplitudes in degrees.
        period_s: perturbation period in seconds (> 0).
    """

    start: tuple[float, float, float] = (0.0, 0.0, 1.5)
    speed: float = 0.0
    heading_deg: float = 0.0
    yaw_amplitude_deg: float = 0.0
    pitch_amplitude_deg: float = 0.0
    period_s: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "start", _vector3(self.start, "start"))
        if not (math.isfinite(self.speed) and self.speed >= 0):
            raise UserError(f"speed must be a finite number >= 0 (m/s), got {self.speed!r}")
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise UserError(f"period_s must be a positive number of seconds, got {self.period_s!r}")
        for name in ("heading_deg", "yaw_amplitude_deg", "pitch_amplitude_deg"):
            _finite(getattr(self, name), name)

    @property
    def moving(self) -> bool:  # type: ignore[override]
        return self.speed != 0 or self.yaw_amplitude_deg != 0 or self.pitch_amplitude_deg != 0

    def pose(self, t: float) -> torch.Tensor:
        t = check_time(t)
        phase = 2 * math.pi * t / self.period_s
        yaw = self.heading_deg + self.yaw_amplitude_deg * math.sin(phase)
        pitch = self.pitch_amplitude_deg * math.sin(phase + math.pi / 2)
        heading = math.radians(self.heading_deg)
        position = (
            self.start[0] + self.speed * t * math.cos(heading),
            self.start[1] + self.speed * t * math.sin(heading),
            self.start[2],
        )
        rotation = transforms.rotation_zyx(yaw, pitch) @ transforms.WORLD_R_CAMERA
        return transforms.rigid(rotation, position)


class Keyframes(Trajectory):
    """Poses given at increasing times, interpolated linearly in position and by slerp in rotation.

    Before the first and after the last key the pose is held.

    Args:
        times: (N,) strictly increasing times in seconds.
        poses: N world_T_object (4, 4) rigid transforms (see `rigid_pose`).
    """

    def __init__(self, times: Sequence[float], poses: Sequence[torch.Tensor]):
        times = [float(t) for t in times]
        if len(times) == 0 or len(times) != len(poses):
            raise UserError(
                f"Keyframes needs as many times as poses (>= 1), got {len(times)} and {len(poses)}"
            )
        increasing = all(b > a for a, b in zip(times, times[1:], strict=False))
        if not all(math.isfinite(t) for t in times) or not increasing:
            raise UserError(f"Keyframes times must be finite and strictly increasing, got {times}")
        self.times = times
        self.poses = [rigid_pose(p, f"Keyframes poses[{k}]") for k, p in enumerate(poses)]
        self.quats = [transforms.quaternion_from_matrix(p[:3, :3]) for p in self.poses]

    @property
    def moving(self) -> bool:  # type: ignore[override]
        return any(not torch.equal(p, self.poses[0]) for p in self.poses[1:])

    def pose(self, t: float) -> torch.Tensor:
        t = check_time(t)
        if t <= self.times[0]:
            return self.poses[0].clone()
        if t >= self.times[-1]:
            return self.poses[-1].clone()
        k = bisect.bisect_right(self.times, t) - 1
        s = (t - self.times[k]) / (self.times[k + 1] - self.times[k])
        rotation = transforms.matrix_from_quaternion(transforms.slerp(self.quats[k], self.quats[k + 1], s))
        position = (1 - s) * self.poses[k][:3, 3] + s * self.poses[k + 1][:3, 3]
        return transforms.rigid(rotation, position)


class CameraAxes(Trajectory):
    """A body trajectory (x forward, y left, z up) carrying a camera that looks along the body's x axis.

    Turns the body's world_T_body into world_T_camera with OpenCV camera axes (x right, y down,
    z forward), as `OnboardCamera` does itself; use it to put a camera on a `Static`, `ConstantVelocity`
    or `Keyframes` path given in vehicle axes.
    """

    def __init__(self, body: Trajectory):
        self.body = body

    @property
    def moving(self) -> bool:  # type: ignore[override]
        return self.body.moving

    def pose(self, t: float) -> torch.Tensor:
        pose = self.body.pose(t)
        pose[:3, :3] = pose[:3, :3] @ transforms.WORLD_R_CAMERA
        return pose


class _Translated(Trajectory):
    def __init__(self, base: Trajectory, offset):
        self.base, self.offset = base, torch.tensor(offset, dtype=torch.float64)

    @property
    def moving(self) -> bool:  # type: ignore[override]
        return self.base.moving

    def pose(self, t: float) -> torch.Tensor:
        pose = self.base.pose(t)
        pose[:3, 3] += self.offset
        return pose
