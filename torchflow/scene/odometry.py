"""What a vehicle's wheels read off its trajectory: the distance travelled, the forward speed and the yaw
rate at any real-valued time, for wheels that roll without slipping and steer with the path's curvature
(`torchflow.scene.parts.Rolling`).

All three are taken along the object's own +x axis (its heading) and about its own +z axis (up):
distance(t) = ∫₀ᵗ x̂(τ)·ṗ(τ) dτ, signed (negative when reversing, and for t < 0), speed(t) = x̂(t)·ṗ(t),
yaw_rate(t) = ω(t)·ẑ(t), ω the angular velocity. Closed forms for the library's trajectories:

- `Static`: all zero.
- `ConstantVelocity`: speed = velocity · x̂ (x̂ at the fixed yaw), distance = speed·t, yaw rate 0.
- `Keyframes`: on each segment the position moves at constant velocity v and the rotation turns at a
  constant rate about one axis a of the body (slerp: R(τ) = R₀·Rot(a, φτ/Δt)), so
  ∫ x̂·v dτ = v·R₀·(eₓ sin(ωτ)/ω + (a×eₓ)(1 − cos ωτ)/ω + a(a·eₓ)(τ − sin(ωτ)/ω)), ω = φ/Δt (Rodrigues'
  formula integrated), summed over the segments before; held before the first and after the last key.
  At a key the later segment's speed and yaw rate are taken (as `Keyframes.pose` takes the later one).

A trajectory that states its own motion (methods `distance(t)`, `speed(t)` and `curvature(t)`, as
`torchflow.scene.paths.LanePath` does) is read from them: yaw rate = speed · curvature.

Any other trajectory is integrated numerically, deterministically: Gauss-Legendre with 8 nodes on panels
of at most `PANEL_S` seconds, the velocity at a node by a central difference of `pose` over ±`STEP_S`
(exact for motions that are polynomials of degree <= 15 in t within a panel and smooth at the scale of
STEP_S; a kink inside a panel costs accuracy there).
"""

from __future__ import annotations

import bisect
import math

import numpy
import torch

from torchflow.scene.trajectory import ConstantVelocity, Keyframes, Static, check_time

__all__ = ["PANEL_S", "STEP_S", "Odometer"]

PANEL_S = 0.25
STEP_S = 1e-4
_NODES, _WEIGHTS = (torch.tensor(a, dtype=torch.float64) for a in numpy.polynomial.legendre.leggauss(8))
_EX = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)


class Odometer:
    """Distance, forward speed and yaw rate of a trajectory at any real-valued time (module docstring).

    Args:
        trajectory: anything with `pose(t)` giving world_T_object (4, 4).
    """

    def __init__(self, trajectory):
        self.trajectory = trajectory
        self._segments = _keyframe_segments(trajectory) if isinstance(trajectory, Keyframes) else None

    def distance(self, t: float) -> float:
        """Signed metres travelled along the object's +x from time 0 to `t` seconds."""
        t = check_time(t)
        path = self.trajectory
        if isinstance(path, Static):
            return 0.0
        if isinstance(path, ConstantVelocity):
            return _forward(path) * t
        if self._segments is not None:
            return _keyframe_distance(path, self._segments, t) - _keyframe_distance(path, self._segments, 0.0)
        if _states_motion(path):
            return float(path.distance(t))
        return _quadrature(path, t)

    def motion(self, t: float) -> tuple[float, float]:
        """(forward speed in m/s along the object's +x, yaw rate in rad/s about its +z) at `t` seconds."""
        t = check_time(t)
        path = self.trajectory
        if isinstance(path, Static):
            return 0.0, 0.0
        if isinstance(path, ConstantVelocity):
            return _forward(path), 0.0
        if self._segments is not None:
            times = path.times
            if t < times[0] or t >= times[-1]:
                return 0.0, 0.0
            k = bisect.bisect_right(times, t) - 1
            velocity, axis, omega, _ = self._segments[k]
            rotation = path.pose(t)[:3, :3]
            return float(velocity @ rotation[:, 0]), omega * float(axis[2])
        if _states_motion(path):
            speed = float(path.speed(t))
            return speed, speed * float(path.curvature(t))
        return _numeric_motion(path, t)


    def curvature(self, t: float) -> float:
        """Signed curvature (1/m, positive turning left) of the path at `t`: yaw rate / forward speed, 0
        while the object stands (|speed| < 1e-9 m/s)."""
        speed, yaw_rate = self.motion(t)
        return 0.0 if abs(speed) < 1e-9 else yaw_rate / speed


def _forward(path: ConstantVelocity) -> float:
    yaw = math.radians(path.yaw_deg)
    return path.velocity[0] * math.cos(yaw) + path.velocity[1] * math.sin(yaw)


def _keyframe_segments(path: Keyframes):
    """Per segment: (world velocity (3,), body rotation axis (3,), rate ω rad/s, distance at its start)."""
    segments, total = [], 0.0
    for k in range(len(path.times) - 1):
        dt = path.times[k + 1] - path.times[k]
        velocity = (path.poses[k + 1][:3, 3] - path.poses[k][:3, 3]) / dt
        q0, q1 = path.quats[k], path.quats[k + 1]
        if float(q0 @ q1) < 0:  # slerp's shorter arc
            q1 = -q1
        w0, v0 = q0[0], q0[1:]
        w1, v1 = q1[0], q1[1:]
        relative_w = float(w0 * w1 + v0 @ v1)  # conj(q0) · q1
        relative_v = w0 * v1 - w1 * v0 - torch.linalg.cross(v0, v1)
        norm = float(relative_v.norm())
        angle = 2.0 * math.atan2(norm, relative_w)
        axis = relative_v / norm if norm > 0 else torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
        segment = (velocity, axis, angle / dt, total)
        total += _segment_distance(path.poses[k][:3, :3], segment, dt)
        segments.append(segment)
    return segments


def _segment_distance(rotation0: torch.Tensor, segment, tau: float) -> float:
    """∫₀^τ x̂·v of one keyframe segment (module docstring), τ seconds into it."""
    velocity, axis, omega, _ = segment
    phi = omega * tau
    if abs(phi) < 1e-6:  # the series of sin and 1 - cos, to O(φ⁴)
        s_over, c_over, rest = tau * (1 - phi * phi / 6), tau * phi / 2, tau * phi * phi / 6
    else:
        s_over, c_over = math.sin(phi) / omega, (1 - math.cos(phi)) / omega
        rest = tau - s_over
    body = _EX * s_over + torch.linalg.cross(axis, _EX) * c_over + axis * float(axis[0]) * rest
    return float(velocity @ (rotation0 @ body))


def _keyframe_distance(path: Keyframes, segments, t: float) -> float:
    """Distance from the first key to time t (held outside the keys)."""
    times = path.times
    if t <= times[0] or not segments:
        return 0.0
    if t >= times[-1]:
        k, tau = len(segments) - 1, times[-1] - times[-2]
    else:
        k = bisect.bisect_right(times, t) - 1
        tau = t - times[k]
    return segments[k][3] + _segment_distance(path.poses[k][:3, :3], segments[k], tau)


def _numeric_motion(path, t: float) -> tuple[float, float]:
    before, after, here = path.pose(t - STEP_S), path.pose(t + STEP_S), path.pose(t)
    velocity = (after[:3, 3] - before[:3, 3]) / (2 * STEP_S)
    spin = here[:3, :3].T @ (after[:3, :3] - before[:3, :3]) / (2 * STEP_S)  # R^T Ṙ = [ω]× in the body
    return float(velocity @ here[:3, 0]), float(spin[1, 0] - spin[0, 1]) / 2


def _quadrature(path, t: float) -> float:
    panels = max(1, math.ceil(abs(t) / PANEL_S))
    edges = torch.linspace(0.0, t, panels + 1, dtype=torch.float64)
    half = (edges[1:] - edges[:-1]) / 2
    nodes = (edges[:-1] + half)[:, None] + half[:, None] * _NODES[None]
    speeds = torch.tensor(
        [_numeric_motion(path, float(x))[0] for x in nodes.reshape(-1)], dtype=torch.float64
    )
    return float((speeds.view(panels, -1) * _WEIGHTS[None] * half[:, None]).sum())


def _states_motion(path) -> bool:
    """Whether a trajectory states its own distance, speed and curvature (module docstring)."""
    return all(callable(getattr(path, name, None)) for name in ("distance", "speed", "curvature"))
