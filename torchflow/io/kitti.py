"""KITTI optical flow and disparity PNG files.

Encodings of the KITTI 2015 scene flow benchmark (Menze & Geiger, "Object Scene Flow for Autonomous
Vehicles", CVPR 2015; devkit io_flow.h and io_disp.h by A. Geiger): flow is a 16-bit RGB PNG, R = 64·u +
2^15, G = 64·v + 2^15, B = 1 where the flow is valid, invalid pixels 0, 0, 0; disparity a 16-bit grey PNG
of 256·d, 0 where invalid.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from torchflow.errors import UserError
from torchflow.io.arrays import float_array
from torchflow.io.png import decode_png, png_header, write_png

__all__ = ["read_kitti_disparity", "read_kitti_flow", "write_kitti_disparity", "write_kitti_flow"]

_SCALE = 64.0
_OFFSET = 2.0**15
_DISPARITY_SCALE = 256.0


def _read_16_bit(path, colour_type: int, expected: str) -> np.ndarray:
    """The pixels of a 16-bit PNG of `colour_type` (0 grey, 2 RGB), or a UserError naming the file, what a
    KITTI file of its kind is (`expected`) and what it is."""
    path = Path(path)
    data = path.read_bytes()
    header = png_header(data, path)
    if header.bit_depth != 16 or header.colour_type != colour_type:
        raise UserError(f"{path}: a KITTI {expected}, this one is {header.describe()}")
    return decode_png(data, path)


def read_kitti_flow(path: str | os.PathLike) -> tuple[torch.Tensor, torch.Tensor]:
    """Read a KITTI flow PNG.

    Args:
        path: a 16-bit RGB PNG; anything else (8-bit, grey such as KITTI disparity maps) raises `ValueError`.

    Returns:
        flow: (2, H, W) float32, CPU, in pixels (u right, v down), in steps of 1/64 px; 0 where invalid,
            as the devkit reads it.
        valid: (H, W) bool, True where the blue channel is non-zero.

    Example:
        >>> flow, valid = read_kitti_flow("000000_10.png")  # doctest: +SKIP
    """
    image = _read_16_bit(path, 2, "flow PNG is 16-bit RGB").astype(np.float32)  # H×W×3 (R, G, B) as on disk
    valid = image[:, :, 2] > 0
    flow = (image[:, :, :2].transpose(2, 0, 1) - _OFFSET) / _SCALE  # exact in float32
    flow[:, ~valid] = 0.0
    return torch.from_numpy(np.ascontiguousarray(flow)), torch.from_numpy(valid)


def write_kitti_flow(path: str | os.PathLike, flow: torch.Tensor, valid: torch.Tensor | None = None) -> None:
    """Write flow as a KITTI flow PNG, atomically.

    Values are rounded to the nearest 1/64 px (error at most 1/128 px; the devkit truncates instead) and
    clamped to the encodable range [-512, 511.984375] px.

    Args:
        path: the file to write.
        flow: (2, H, W) floating-point tensor on any device, channel 0 = u, channel 1 = v, in pixels.
        valid: optional (H, W) mask, non-zero where the flow is valid; pixels with non-finite flow are
            written invalid whatever it says. None: valid wherever the flow is finite.
    """
    tensor = torch.as_tensor(flow)
    # round(64 x) + 2^15 equals round(64 x + 2^15), rounding half to even, and is exact in float32 for
    # float32 x: float64 only for float64 flow
    exact = torch.float64 if tensor.dtype == torch.float64 else torch.float32
    uv = torch.from_numpy(float_array(tensor, "flow", channels=2, dtype=exact))
    keep = torch.isfinite(uv[0] * 0 + uv[1])  # u * 0 is NaN where u is NaN or infinite, else 0
    if valid is not None:
        mask = torch.as_tensor(valid)
        if mask.shape != keep.shape:
            raise UserError(
                f"valid must have shape {tuple(keep.shape)} (H, W) like flow, got {tuple(mask.shape)}"
            )
        keep &= mask.detach().cpu() != 0
    encoded = (uv * _SCALE).round_().add_(_OFFSET).clamp_(0, 65535).masked_fill_(~keep, 0)
    image = torch.empty((*keep.shape, 3), dtype=torch.uint16)  # H×W×3, invalid pixels 0, 0, 0
    image[:, :, :2] = encoded.permute(1, 2, 0)
    image[:, :, 2] = keep
    write_png(path, image.numpy())


def read_kitti_disparity(path: str | os.PathLike) -> tuple[torch.Tensor, torch.Tensor]:
    """Read a KITTI disparity PNG.

    Args:
        path: a 16-bit grey PNG; anything else (8-bit, RGB such as KITTI flow maps) raises `UserError`.

    Returns:
        disparity: (H, W) float32, CPU, in pixels, in steps of 1/256 px; 0 where invalid.
        valid: (H, W) bool, True where the stored value is non-zero.

    Example:
        >>> disparity, valid = read_kitti_disparity("disp_occ_0/000000_10.png")  # doctest: +SKIP
    """
    stored = _read_16_bit(path, 0, "disparity PNG is 16-bit grey")
    disparity = stored.astype(np.float32) / np.float32(_DISPARITY_SCALE)  # exact in float32
    return torch.from_numpy(disparity), torch.from_numpy(stored > 0)


def write_kitti_disparity(
    path: str | os.PathLike, disparity: torch.Tensor, valid: torch.Tensor | None = None
) -> None:
    """Write disparity as a KITTI disparity PNG (uint16 256·d, 0 invalid), atomically.

    Values are rounded to the nearest 1/256 px and clamped to [1/256, 65535/256] px where valid, so that
    a valid pixel never reads back as invalid.

    Args:
        path: the file to write.
        disparity: (H, W) floating-point tensor on any device, in pixels.
        valid: optional (H, W) mask, non-zero where the disparity is valid; pixels with non-finite or
            negative disparity are written invalid whatever it says. None: valid wherever it is finite
            and >= 0.

    Example:
        >>> write_kitti_disparity("disp_0/frame_0000.png", pair["disparity"])  # doctest: +SKIP
    """
    array = float_array(disparity, "disparity", dtype=torch.float64)
    keep = np.isfinite(array) & (np.nan_to_num(array, nan=-1.0) >= 0)
    if valid is not None:
        mask = torch.as_tensor(valid)
        if tuple(mask.shape) != keep.shape:
            raise UserError(
                f"valid must have shape {keep.shape} (H, W) like disparity, got {tuple(mask.shape)}"
            )
        keep &= mask.detach().cpu().numpy() != 0
    encoded = np.clip(np.rint(np.where(keep, array, 0.0) * _DISPARITY_SCALE), 1, 65535)
    write_png(path, np.where(keep, encoded, 0).astype(np.uint16))
