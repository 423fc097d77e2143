"""Pinhole camera intrinsics, projection and unprojection.

Conventions, stated once here and used everywhere in torchflow:

- Camera axes follow OpenCV: x right, y down, z forward (the viewing direction).
- Pixel (i, j) is column i, row j. It covers the square [i, i + 1) × [j, j + 1) of continuous image
  coordinates (u, v), u to the right and v down, so its centre is at (i + 0.5, j + 0.5).
- A camera-space point (x, y, z) with z > 0 projects to u = fx · x / z + cx, v = fy · y / z + cy.
  With cx = width / 2 and cy = height / 2 the optical axis passes through the middle of the image.
- Depth is camera-space z, not the distance along the ray.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import torch

from torchflow.arguments import check_size
from torchflow.errors import UserError

__all__ = ["Intrinsics", "normalised_ray", "size_argument"]


def size_argument(
    size, width=None, height=None, *, caller: str, default=None, old: str = "width=..., height=..."
) -> tuple[int, int]:
    """The (H, W) of a function taking `size=(H, W)` and, for one release, the deprecated `width=` and
    `height=` keywords (a DeprecationWarning names `caller`; one left out takes `default`'s).

    Args:
        size: (H, W), or None for `default` (or for the deprecated keywords).
        width, height: the deprecated keywords, None where not given.
        caller: the function's name, for the messages.
        default: (H, W) when nothing is given; None: `size` is required.
        old: the deprecated call's arguments, for the warning.

    Returns:
        (H, W) checked by `torchflow.arguments.check_size`.
    """
    if width is None and height is None:
        if size is None and default is None:
            raise UserError(f"{caller} needs size=(H, W) in pixels")
        return check_size(default if size is None else size)
    if size is not None:
        raise UserError(f"{caller}: give size=(H, W), not size and the deprecated width=/height= too")
    warnings.warn(
        f"{caller}({old}) is deprecated; pass size=(H, W) (height first, torch's order)",
        DeprecationWarning,
        stacklevel=3,
    )
    default_height, default_width = (None, None) if default is None else default
    height = default_height if height is None else height
    width = default_width if width is None else width
    if height is None or width is None:
        missing = "height" if height is None else "width"
        raise UserError(f"{caller} needs {missing} too (better: size=(H, W))")
    return check_size((height, width), f"(height, width) of {caller}")


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of one camera, in pixels.

    Attributes:
        fx: focal length along u, in pixels (> 0).
        fy: focal length along v, in pixels (> 0).
        cx: principal point u, in continuous pixel coordinates (pixel centres at integer + 0.5).
        cy: principal point v.
        width: image width W in pixels (> 0).
        height: image height H in pixels (> 0).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise UserError(f"Intrinsics.{name} must be a finite number, got {value!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise UserError(f"Intrinsics focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        check_size((self.height, self.width), "Intrinsics (height, width)")

    @classmethod
    def from_focal_length(
        cls,
        focal_mm: float,
        sensor_width_mm: float,
        *,
        size: tuple[int, int] | None = None,
        width: int | None = None,
        height: int | None = None,
    ) -> Intrinsics:
        """Intrinsics of a lens of focal length `focal_mm` on a sensor `sensor_width_mm` wide.

        Pixels are square (fy = fx) and the principal point is the image centre.

        Args:
            focal_mm: the focal length in mm (> 0).
            sensor_width_mm: the sensor's (film back's) width in mm (> 0).
            size: (H, W) of the image in pixels.
            width, height: deprecated (one release): use `size=(H, W)`.

        Example:
            >>> Intrinsics.from_focal_length(35.0, 36.0, size=(240, 320)).fx
            311.1111111111111
        """
        height, width = size_argument(size, width, height, caller="Intrinsics.from_focal_length")
        if not (math.isfinite(focal_mm) and focal_mm > 0):
            raise UserError(f"focal_mm must be a positive finite number, got {focal_mm!r}")
        if not (math.isfinite(sensor_width_mm) and sensor_width_mm > 0):
            raise UserError(f"sensor_width_mm must be a positive finite number, got {sensor_width_mm!r}")
        f = focal_mm / sensor_width_mm * width
        return cls(fx=f, fy=f, cx=width / 2.0, cy=height / 2.0, width=width, height=height)

    @property
    def size(self) -> tuple[int, int]:
        """(H, W), the image size."""
        return (self.height, self.width)

    @property
    def K(self) -> torch.Tensor:
        """The 3×3 calibration matrix, float64."""
        return torch.tensor(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=torch.float64
        )

    def scaled(
        self,
        size: tuple[int, int] | int | None = None,
        width: int | None = None,
        *,
        height: int | None = None,
    ) -> Intrinsics:
        """The same camera rendering at `size` (H, W): focal lengths and principal point scale with it.

        The former `scaled(height, width)` still works for one release, with a DeprecationWarning.
        """
        if width is None and height is None:
            height, width = check_size(size)
        else:
            height = size if height is None else height
            height, width = size_argument(
                None, width, height, caller="Intrinsics.scaled", old="height, width"
            )
        sx, sy = width / self.width, height / self.height
        return Intrinsics(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, width, height)

    def project(self, points: torch.Tensor) -> torch.Tensor:
        """Project camera-space points to continuous pixel coordinates.

        Args:
            points: (..., 3) camera-space points with z > 0.

        Returns:
            (..., 2) pixel coordinates (u, v); points with z <= 0 give non-finite or meaningless values,
            so callers mask them by depth first.
        """
        if points.shape[-1] != 3:
            raise UserError(f"points must have shape (..., 3), got {tuple(points.shape)}")
        z = points[..., 2]
        u = self.fx * points[..., 0] / z + self.cx
        v = self.fy * points[..., 1] / z + self.cy
        return torch.stack((u, v), dim=-1)

    def unproject(self, uv: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """Lift pixel coordinates with camera-space depth back to camera-space points.

        Args:
            uv: (..., 2) continuous pixel coordinates.
            depth: (...) camera-space z.

        Returns:
            (..., 3) camera-space points.
        """
        if uv.shape[-1] != 2:
            raise UserError(f"uv must have shape (..., 2), got {tuple(uv.shape)}")
        if depth.shape != uv.shape[:-1]:
            raise UserError(f"depth must have shape {tuple(uv.shape[:-1])}, got {tuple(depth.shape)}")
        rx, ry = self.ray(uv[..., 0], uv[..., 1])
        return torch.stack((rx * depth, ry * depth, depth), dim=-1)

    def pixel_rays(self, dtype: torch.dtype = torch.float32, device: torch.device | str | None = None):
        """Ray directions through every pixel centre, normalised to z = 1.

        Returns:
            (rx, ry): rx (W,) = (i + 0.5 - cx) / fx and ry (H,) = (j + 0.5 - cy) / fy; the ray through
            pixel (i, j) is (rx[i], ry[j], 1).
        """
        cols = torch.arange(self.width, dtype=torch.float64, device=device) + 0.5
        rows = torch.arange(self.height, dtype=torch.float64, device=device) + 0.5
        rx, ry = self.ray(cols, rows)
        return rx.to(dtype), ry.to(dtype)

    def ray(self, u, v):
        """The ray through continuous pixel coordinates (u, v), normalised to z = 1 (`normalised_ray`).

        Args:
            u, v: tensors (or numbers) of one shape, or broadcastable.

        Returns:
            (rx, ry) = ((u - cx) / fx, (v - cy) / fy): the ray is (rx, ry, 1).
        """
        return normalised_ray(u, v, self.fx, self.fy, self.cx, self.cy)

    def centre_rays(self, row: torch.Tensor, col: torch.Tensor, dtype: torch.dtype = torch.float32):
        """The rays through the centres of pixels (row, col), normalised to z = 1.

        Args:
            row, col: (N,) integer tensors, pixel rows and columns.
            dtype: of the result; the rays are formed in float64 and then cast, so they equal the
                entries of `pixel_rays` bit for bit.

        Returns:
            (rx, ry), each (N,).
        """
        rx, ry = self.ray(col.to(torch.float64) + 0.5, row.to(torch.float64) + 0.5)
        return rx.to(dtype), ry.to(dtype)


def normalised_ray(u, v, fx, fy, cx, cy):
    """(rx, ry) = ((u - cx) / fx, (v - cy) / fy): the ray (rx, ry, 1) through continuous pixel
    coordinates (u, v) of a camera with focal lengths fx, fy and principal point (cx, cy).

    The one place the pixel-ray formula is written (`Intrinsics.ray`, `pixel_rays`, `centre_rays` and
    `unproject` call it; the rasteriser calls it with per-item tensors of a batch of cameras), so every
    ray in torchflow is formed in the same order of operations, bit for bit alike.
    """
    return (u - cx) / fx, (v - cy) / fy
