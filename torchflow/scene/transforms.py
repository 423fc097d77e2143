"""Rigid transforms as (4, 4) float64 matrices, `dst_T_src` mapping src coordinates into dst.

World frame: ISO 8855 vehicle axes (x forward, y left, z up), metres. Camera frame: OpenCV axes
(x right, y down, z forward). Angles are in degrees at the public surface, radians inside.
"""

from __future__ import annotations

import math

import torch

__all__ = [
    "WORLD_R_CAMERA",
    "apply",
    "inverse",
    "matrix_from_quaternion",
    "quaternion_from_matrix",
    "rigid",
    "rotation_zyx",
    "slerp",
]

# camera axes (x right, y down, z forward) expressed in the world/vehicle frame (x forward, y left, z up)
WORLD_R_CAMERA = torch.tensor([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]], dtype=torch.float64)


def rotation_zyx(yaw_deg: float = 0.0, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> torch.Tensor:
    """(3, 3) rotation R = Rz(yaw) · Ry(-pitch) · Rx(roll) in the vehicle frame.

    Yaw turns left (towards +y), pitch raises the nose (towards +z), roll tilts right side down.
    Angles may be 0-d tensors: then R is built from torch operations in their dtype and is
    differentiable in them (for fitting a pose by gradient descent).
    """
    if any(isinstance(a, torch.Tensor) for a in (yaw_deg, pitch_deg, roll_deg)):
        return _rotation_zyx_tensor(yaw_deg, pitch_deg, roll_deg)
    yaw, pitch, roll = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    cz, sz = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    rz = torch.tensor([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    ry = torch.tensor([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]], dtype=torch.float64)
    rx = torch.tensor([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]], dtype=torch.float64)
    return rz @ ry @ rx


def _rotation_zyx_tensor(yaw_deg, pitch_deg, roll_deg) -> torch.Tensor:
    like = next(a for a in (yaw_deg, pitch_deg, roll_deg) if isinstance(a, torch.Tensor))
    dtype = like.dtype if like.is_floating_point() else torch.float64
    yaw, pitch, roll = (
        torch.deg2rad(torch.as_tensor(a, dtype=dtype, device=like.device))
        for a in (yaw_deg, pitch_deg, roll_deg)
    )
    cz, sz, cp, sp, cr, sr = yaw.cos(), yaw.sin(), pitch.cos(), pitch.sin(), roll.cos(), roll.sin()
    zero, one = torch.zeros_like(cz), torch.ones_like(cz)

    def matrix(*rows):
        return torch.stack([torch.stack(row) for row in rows])

    rz = matrix((cz, -sz, zero), (sz, cz, zero), (zero, zero, one))
    ry = matrix((cp, zero, -sp), (zero, one, zero), (sp, zero, cp))
    rx = matrix((one, zero, zero), (zero, cr, -sr), (zero, sr, cr))
    return rz @ ry @ rx


def rigid(rotation: torch.Tensor, translation) -> torch.Tensor:
    """(4, 4) float64 transform from a (3, 3) rotation and a (3,) translation."""
    pose = torch.eye(4, dtype=torch.float64)
    pose[:3, :3] = rotation.to(torch.float64)
    pose[:3, 3] = torch.as_tensor(translation, dtype=torch.float64)
    return pose


def inverse(pose: torch.Tensor) -> torch.Tensor:
    """Inverse of a rigid (4, 4) transform, exact in structure (R^T, -R^T t)."""
    rotation_t = pose[:3, :3].transpose(0, 1)
    out = torch.eye(4, dtype=pose.dtype, device=pose.device)
    out[:3, :3] = rotation_t
    out[:3, 3] = -(rotation_t @ pose[:3, 3])
    return out


def apply(pose: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Transform (N, 3) points by a (4, 4) pose (in the pose's dtype)."""
    return points @ pose[:3, :3].transpose(0, 1) + pose[:3, 3]


def quaternion_from_matrix(rotation: torch.Tensor) -> torch.Tensor:
    """(4,) unit quaternion (w, x, y, z) of a (3, 3) rotation (Shepperd's method)."""
    m = rotation.to(torch.float64)
    trace = float(m[0, 0] + m[1, 1] + m[2, 2])
    diag = [float(m[0, 0]), float(m[1, 1]), float(m[2, 2])]
    if trace > max(diag):
        s = math.sqrt(1.0 + trace) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif diag[0] >= diag[1] and diag[0] >= diag[2]:
        s = math.sqrt(1.0 + diag[0] - diag[1] - diag[2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif diag[1] >= diag[2]:
        s = math.sqrt(1.0 + diag[1] - diag[0] - diag[2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + diag[2] - diag[0] - diag[1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = torch.tensor([float(v) for v in q], dtype=torch.float64)
    return q / q.norm()


def matrix_from_quaternion(q: torch.Tensor) -> torch.Tensor:
    """(3, 3) rotation of a (4,) quaternion (w, x, y, z); normalised first."""
    w, x, y, z = (float(v) for v in q / q.norm())
    return torch.tensor(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ],
        dtype=torch.float64,
    )


def slerp(q0: torch.Tensor, q1: torch.Tensor, s: float) -> torch.Tensor:
    """Spherical linear interpolation between unit quaternions, s in [0, 1], along the shorter arc."""
    dot = float(q0 @ q1)
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 1 - 1e-12:
        q = q0 + s * (q1 - q0)
        return q / q.norm()
    theta = math.acos(min(dot, 1.0))
    return (math.sin((1 - s) * theta) * q0 + math.sin(s * theta) * q1) / math.sin(theta)
