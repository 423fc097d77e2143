"""Middlebury .flo optical flow files.

Format after Baker et al., "A Database and Evaluation Methodology for Optical Flow" (IJCV 2011), and the
format description in the Middlebury flow code (flowIO.cpp): bytes 0-3 the tag "PIEH" (the little-endian
float 202021.25), bytes 4-7 int32 width, bytes 8-11 int32 height, then width·height (u, v) float32 pairs,
interleaved, row after row, all little-endian. A pixel whose |u| or |v| exceeds 1e9 is "unknown".
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import torch

from torchflow.errors import UserError
from torchflow.io.arrays import float_array
from torchflow.io.atomic import atomic_path

__all__ = ["UNKNOWN_FLOW", "UNKNOWN_FLOW_THRESHOLD", "read_flo", "write_flo"]

_TAG = b"PIEH"  # == struct.pack("<f", 202021.25)
_HEADER = struct.Struct("<4sii")
UNKNOWN_FLOW_THRESHOLD = 1e9
"""Middlebury's threshold: a pixel with |u| or |v| above it has unknown flow."""
UNKNOWN_FLOW = 1e10
"""The value written for unknown flow (UNKNOWN_FLOW in Middlebury's flowIO.h)."""


def read_flo(path: str | os.PathLike, unknown_to_nan: bool = False) -> torch.Tensor:
    """Read a Middlebury .flo file.

    Args:
        path: the .flo file.
        unknown_to_nan: if True, pixels that flowIO.cpp's `unknown_flow` calls unknown (|u| or |v| > 1e9,
            or either one NaN) become NaN in both channels; if False (default), every value is returned as
            written, markers included.

    Returns:
        Flow of shape (2, H, W), float32, CPU: channel 0 = u (right), channel 1 = v (down), in pixels.

    Example:
        >>> flow = read_flo("frame_0001.flo", unknown_to_nan=True)  # doctest: +SKIP
    """
    path = Path(path)
    data = path.read_bytes()
    if len(data) < _HEADER.size:
        raise UserError(f"{path}: truncated .flo file: {len(data)} bytes, shorter than the 12-byte header")
    tag, width, height = _HEADER.unpack_from(data)
    if tag != _TAG:
        raise UserError(f"{path}: not a .flo file: magic {tag!r}, expected {_TAG!r} (float 202021.25)")
    if width < 1 or height < 1:
        raise UserError(f"{path}: .flo header gives an impossible size width={width}, height={height}")
    expected = _HEADER.size + 8 * width * height
    if len(data) < expected:
        raise UserError(
            f"{path}: truncated .flo file: header says {width}x{height} ({expected} bytes), "
            f"file has {len(data)}"
        )
    if len(data) > expected:
        raise UserError(
            f"{path}: .flo size does not match the data: header says {width}x{height} ({expected} bytes), "
            f"file has {len(data)}"
        )
    flow = np.frombuffer(data, "<f4", 2 * width * height, _HEADER.size).reshape(height, width, 2)
    flow = flow.transpose(2, 0, 1).astype(np.float32)  # 2×H×W, a native-endian, writable copy
    if unknown_to_nan:
        flow[:, _unknown(flow)] = np.nan
    return torch.from_numpy(flow)


def write_flo(path: str | os.PathLike, flow: torch.Tensor) -> None:
    """Write flow as a Middlebury .flo file, atomically.

    Pixels with a non-finite u or v (NaN, ±inf) are written as unknown, u = v = 1e10 (flowIO.h's
    UNKNOWN_FLOW), so that every tool reads them as unknown; `read_flo(path, unknown_to_nan=True)` gives
    NaN back. Finite values above 1e9 are written as they are, and so are unknown to other readers too.

    Args:
        path: the file to write.
        flow: (2, H, W) floating-point tensor on any device, channel 0 = u, channel 1 = v; cast to float32.
    """
    array = float_array(flow, "flow", channels=2)
    _, height, width = array.shape
    interleaved = np.empty((height, width, 2), "<f4")  # H×W×(u, v), as on disk
    interleaved[:, :, 0], interleaved[:, :, 1] = array  # faster than one transposing copy
    finite = np.isfinite(array[0]) & np.isfinite(array[1])
    if not finite.all():
        interleaved[~finite] = UNKNOWN_FLOW
    with atomic_path(path) as tmp, open(tmp, "wb") as file:
        file.write(_HEADER.pack(_TAG, width, height))
        file.write(interleaved.data)


def _unknown(flow: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels of a (2, H, W) flow that the Middlebury convention calls unknown."""
    return ((np.abs(flow) > UNKNOWN_FLOW_THRESHOLD) | np.isnan(flow)).any(axis=0)
