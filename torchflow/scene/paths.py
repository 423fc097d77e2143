"""Paths in the road plane: centre lines made of straight lines and circular arcs, and `LanePath`, a rigid
trajectory that drives along one at a constant speed.

A `CentreLine` starts at a point (x, y) with a heading and runs through its pieces in order: `Line(length)`
and `Arc(radius, angle_deg)` (a positive angle turns left, towards +y of the heading). Its tangent is
continuous at every joint (the pieces meet with the same heading), so a body driving along it turns
smoothly. Position and heading at arc length s are closed forms: on a line p(s) = p0 + s (cos θ0, sin θ0);
on an arc of signed curvature κ = ±1 / radius, θ(s) = θ0 + κ s and
p(s) = p0 + ((sin θ - sin θ0) / κ, -(cos θ - cos θ0) / κ). Before s = 0 and past its end the line goes on
straight along its end tangents, so every real s has a point.

`CentreLine.offset(d)` is the line d metres to its left (d < 0: to its right) — for an arc, the concentric
arc of radius `radius - d` for a left turn, `radius + d` for a right one — which is how a lane's own path
is made from a road's centre line: its arc length is the lane's own.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from torchflow.errors import UserError
from torchflow.scene import transforms
from torchflow.scene.trajectory import Trajectory, check_time

__all__ = ["Arc", "CentreLine", "LanePath", "Line", "Swaying"]


def _finite(value, name: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise UserError(f"{name} must be a finite number, got {value!r}")
    if positive and not value > 0:
        raise UserError(f"{name} must be > 0, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Line:
    """A straight piece of a centre line, `length` metres (> 0) along the current heading."""

    length: float

    def __post_init__(self):
        object.__setattr__(self, "length", _finite(self.length, "Line.length", positive=True))

    @property
    def curvature(self) -> float:
        return 0.0


@dataclass(frozen=True)
class Arc:
    """A circular piece of a centre line: `radius` metres (> 0), turning by `angle_deg` (non-zero; > 0 turns
    left, < 0 right). Its length is radius · |angle| in radians."""

    radius: float
    angle_deg: float

    def __post_init__(self):
        object.__setattr__(self, "radius", _finite(self.radius, "Arc.radius", positive=True))
        angle = _finite(self.angle_deg, "Arc.angle_deg")
        if angle == 0:
            raise UserError("Arc.angle_deg must be non-zero (a straight piece is a Line)")
        object.__setattr__(self, "angle_deg", angle)

    @property
    def length(self) -> float:
        return self.radius * abs(math.radians(self.angle_deg))

    @property
    def curvature(self) -> float:
        """Signed curvature, 1 / m: > 0 turning left."""
        return math.copysign(1.0 / self.radius, self.angle_deg)


class CentreLine:
    """A path in the plane z = 0 of lines and arcs, tangent-continuous (module docstring).

    Args:
        pieces: `Line`s and `Arc`s, in order (at least one).
        start: (x, y) of the point at s = 0, metres.
        heading_deg: direction at s = 0, degrees left of the world x axis.
    """

    def __init__(self, pieces: Sequence[Line | Arc], start=(0.0, 0.0), heading_deg: float = 0.0):
        pieces = tuple(pieces)
        if not pieces or not all(isinstance(p, Line | Arc) for p in pieces):
            raise UserError(f"CentreLine pieces must be a non-empty sequence of Line and Arc, got {pieces!r}")
        start = tuple(start)
        if len(start) != 2:
            raise UserError(f"CentreLine start must be (x, y), got {start!r}")
        self.pieces = pieces
        self.start = tuple(_finite(v, "CentreLine start") for v in start)
        self.heading_deg = _finite(heading_deg, "CentreLine heading_deg")
        # Each piece's (s, x, y, heading) at its start, each from the end of the one before.
        s, x, y, theta = 0.0, *self.start, math.radians(self.heading_deg)
        rows = []
        for piece in pieces:
            rows.append((s, x, y, theta, piece.curvature))
            x, y, theta = _advance(x, y, theta, piece.curvature, piece.length)
            s += piece.length
        self.length = s
        self.end = (x, y, theta)
        self._table = torch.tensor(rows, dtype=torch.float64)  # P×5: s, x, y, θ, κ

    def __repr__(self) -> str:
        return f"CentreLine({list(self.pieces)!r}, start={self.start!r}, heading_deg={self.heading_deg!r})"

    def at(self, s) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(x, y, heading in radians) at arc lengths `s` (any shape, float64), each of `s`'s shape.

        Before 0 the first piece's start tangent is followed back, past `length` the end tangent on.
        """
        s = torch.as_tensor(s, dtype=torch.float64).contiguous()
        table = self._table
        k = (torch.searchsorted(table[:, 0].contiguous(), s.reshape(-1), right=True) - 1).clamp(min=0)
        s0, x0, y0, theta0, kappa = table[k].unbind(1)
        u = s.reshape(-1) - s0
        end = torch.tensor(self.end, dtype=torch.float64)
        past = s.reshape(-1) > self.length
        # Past the end: the last piece's end point, then straight on.
        u = torch.where(past, s.reshape(-1) - self.length, u)
        x0, y0, theta0 = (torch.where(past, end[i], v) for i, v in enumerate((x0, y0, theta0)))
        kappa = torch.where(past | (s.reshape(-1) < 0), 0.0, kappa)
        x, y, theta = _advance_tensor(x0, y0, theta0, kappa, u)
        return x.view_as(s), y.view_as(s), theta.view_as(s)

    def curvature(self, s) -> torch.Tensor:
        """Signed curvature (1 / m, > 0 turning left) at arc lengths `s`; 0 on lines and beyond the ends."""
        s = torch.as_tensor(s, dtype=torch.float64).contiguous()
        table = self._table
        k = (torch.searchsorted(table[:, 0].contiguous(), s.reshape(-1), right=True) - 1).clamp(min=0)
        inside = (s.reshape(-1) >= 0) & (s.reshape(-1) <= self.length)
        return torch.where(inside, table[k, 4], 0.0).view_as(s)

    def point(self, s, lateral=0.0) -> torch.Tensor:
        """(..., 2) points `lateral` metres left of the line (right where < 0) at arc lengths `s`; `s` and
        `lateral` broadcast."""
        x, y, theta = self.at(s)
        lateral = torch.as_tensor(lateral, dtype=torch.float64)
        return torch.stack((x - lateral * torch.sin(theta), y + lateral * torch.cos(theta)), -1)

    def offset(self, lateral: float) -> CentreLine:
        """The parallel line `lateral` metres to the left (right where < 0); an arc becomes the concentric
        arc of radius `radius - lateral` turning left (`radius + lateral` turning right), which must stay
        > 0."""
        lateral = _finite(lateral, "lateral")
        pieces = []
        for piece in self.pieces:
            if isinstance(piece, Line):
                pieces.append(piece)
                continue
            radius = piece.radius - lateral * math.copysign(1.0, piece.angle_deg)
            if radius <= 0:
                raise UserError(
                    f"lateral offset {lateral} m crosses the centre of an arc of radius {piece.radius} m"
                )
            pieces.append(Arc(radius, piece.angle_deg))
        x, y = self.point(0.0, lateral).tolist()
        return CentreLine(pieces, (x, y), self.heading_deg)

    def head(self, length: float) -> list[Line | Arc]:
        """The pieces of the line's first `length` metres (0 < length): its pieces up to there, the one
        `length` ends in cut short, which must be a `Line` (or the end tangent's line beyond the end)."""
        length = _finite(length, "length", positive=True)
        pieces, done = [], 0.0
        for piece in self.pieces:
            if done + piece.length >= length:
                if isinstance(piece, Arc) and done + piece.length > length:
                    raise UserError(f"head({length}) ends inside an arc; it must end on a line")
                return [*pieces, Line(length - done) if isinstance(piece, Line) else piece]
            pieces.append(piece)
            done += piece.length
        return [*pieces, Line(length - done)]

    def stations(self, start: float = 0.0, stop: float | None = None, step: float = 2.0) -> torch.Tensor:
        """(N,) float64 increasing arc lengths from `start` to `stop` (default the end) at most `step`
        metres apart, at most 3° of turn apart on arcs, and at every joint between pieces in between:
        where a mesh along the line puts its vertices."""
        stop = self.length if stop is None else stop
        if not stop > start:
            raise UserError(f"stations need stop > start, got {start}, {stop}")
        out = [torch.tensor([start], dtype=torch.float64)]
        bounds = [start, *(s for s in self._table[1:, 0].tolist() if start < s < stop), stop]
        for a, b in zip(bounds, bounds[1:], strict=False):
            kappa = abs(float(self.curvature(torch.tensor((a + b) / 2, dtype=torch.float64))))
            longest = step if kappa == 0 else min(step, math.radians(3.0) / kappa)
            n = max(1, math.ceil((b - a) / longest - 1e-9))
            segment = a + (b - a) * torch.arange(1, n + 1, dtype=torch.float64) / n
            segment[-1] = b  # exactly, so that meshes meeting at a station share its vertices bit for bit
            out.append(segment)
        return torch.cat(out)


def _advance(x: float, y: float, theta: float, kappa: float, u: float) -> tuple[float, float, float]:
    if kappa == 0:
        return x + u * math.cos(theta), y + u * math.sin(theta), theta
    end = theta + kappa * u
    return x + (math.sin(end) - math.sin(theta)) / kappa, y - (math.cos(end) - math.cos(theta)) / kappa, end


def _advance_tensor(x0, y0, theta0, kappa, u):
    """`_advance` over tensors: lines where kappa == 0, arcs elsewhere."""
    straight = kappa == 0
    safe = torch.where(straight, 1.0, kappa)
    theta = theta0 + kappa * u
    x = torch.where(straight, x0 + u * torch.cos(theta0), x0 + (torch.sin(theta) - torch.sin(theta0)) / safe)
    y = torch.where(straight, y0 + u * torch.sin(theta0), y0 - (torch.cos(theta) - torch.cos(theta0)) / safe)
    return x, y, theta


class LanePath(Trajectory):
    """A body driving along a `CentreLine` at constant speed: world_T_body with x along the tangent, y to
    its left, z up, `height` metres above the road.

    At time t the body is `distance(t) = speed_mps · t` metres along the line from `start_m`
    (`reverse`: back along it, facing backwards), so `speed(t)` is `speed_mps` at every t and the pose is
    continuous in t, position and heading alike (the line is tangent-continuous); before the line's
    start and past its end it drives straight on along the end tangent. `curvature(t)` is the signed
    curvature of the path under the body (1 / m, > 0 turning left in the body's own sense), what a
    steering wheel follows. Put a camera on it with `CameraAxes(LanePath(...))`.

    Args:
        line: the path (usually a lane: a road's centre line `offset` to the lane's centre).
        speed_mps: speed in m/s, >= 0.
        start_m: arc length of the body at t = 0, metres.
        height: z of the body's origin, metres.
        reverse: drive towards decreasing arc length.
    """

    def __init__(
        self, line: CentreLine, speed_mps: float, start_m: float = 0.0, height: float = 0.0, reverse=False
    ):
        if not isinstance(line, CentreLine):
            raise UserError(f"LanePath line must be a CentreLine, got {type(line).__name__}")
        self.line = line
        self.speed_mps = _finite(speed_mps, "speed_mps")
        if self.speed_mps < 0:
            raise UserError(f"speed_mps must be >= 0 (m/s), got {speed_mps!r}")
        self.start_m = _finite(start_m, "start_m")
        self.height = _finite(height, "height")
        if not isinstance(reverse, bool):
            raise UserError(f"reverse must be a bool, got {reverse!r}")
        self.reverse = reverse

    @property
    def moving(self) -> bool:  # type: ignore[override]
        return self.speed_mps != 0

    def distance(self, t: float) -> float:
        """Metres driven from t = 0 to t (negative before 0): speed_mps · t."""
        return self.speed_mps * check_time(t)

    def speed(self, t: float) -> float:
        """Speed along the path at time t, m/s (constant: `speed_mps`)."""
        check_time(t)
        return self.speed_mps

    def arc_length(self, t: float) -> float:
        """The body's arc length along `line` at time t, metres."""
        return self.start_m + (-1.0 if self.reverse else 1.0) * self.distance(t)

    def curvature(self, t: float) -> float:
        """Signed curvature under the body at t, 1 / m, > 0 when the body turns left."""
        kappa = float(self.line.curvature(torch.tensor(self.arc_length(t), dtype=torch.float64)))
        return -kappa if self.reverse else kappa

    def pose(self, t: float) -> torch.Tensor:
        x, y, theta = (float(v) for v in self.line.at(torch.tensor(self.arc_length(t), dtype=torch.float64)))
        heading = math.degrees(theta) + (180.0 if self.reverse else 0.0)
        return transforms.rigid(transforms.rotation_zyx(heading), (x, y, self.height))

    def __repr__(self) -> str:
        return (
            f"LanePath({self.line!r}, speed_mps={self.speed_mps!r}, start_m={self.start_m!r}, "
            f"height={self.height!r}, reverse={self.reverse!r})"
        )


class Swaying(Trajectory):
    """A body trajectory with the on-board camera's periodic perturbation (`OnboardCamera`'s) on top:
    world_T_body(t) · R(yaw(t), pitch(t)), yaw(t) = yaw_amplitude_deg · sin(2π t / period_s) and
    pitch(t) = pitch_amplitude_deg · sin(2π t / period_s + π/2), about the body's own axes (so on a
    straight `LanePath` it is `OnboardCamera`'s pose, in body axes). `distance`, `speed` and `curvature`
    are the body's.

    Args:
        body: the trajectory perturbed (a `LanePath`).
        yaw_amplitude_deg, pitch_amplitude_deg: amplitudes in degrees.
        period_s: the period in seconds (> 0).
    """

    def __init__(self, body: LanePath, yaw_amplitude_deg: float, pitch_amplitude_deg: float, period_s: float):
        self.body = body
        self.yaw_amplitude_deg = _finite(yaw_amplitude_deg, "yaw_amplitude_deg")
        self.pitch_amplitude_deg = _finite(pitch_amplitude_deg, "pitch_amplitude_deg")
        self.period_s = _finite(period_s, "period_s", positive=True)

    @property
    def moving(self) -> bool:  # type: ignore[override]
        return self.body.moving or self.yaw_amplitude_deg != 0 or self.pitch_amplitude_deg != 0

    def distance(self, t: float) -> float:
        return self.body.distance(t)

    def speed(self, t: float) -> float:
        return self.body.speed(t)

    def curvature(self, t: float) -> float:
        return self.body.curvature(t)

    def pose(self, t: float) -> torch.Tensor:
        phase = 2 * math.pi * check_time(t) / self.period_s
        yaw = self.yaw_amplitude_deg * math.sin(phase)
        pitch = self.pitch_amplitude_deg * math.sin(phase + math.pi / 2)
        pose = self.body.pose(t)
        pose[:3, :3] = pose[:3, :3] @ transforms.rotation_zyx(yaw, pitch)
        return pose
