"""OpenEXR files of named float32 channels (flow as "u", "v"; depth as "Z"), through the OpenEXR bindings.

Written single-part, scanline, with a lossless compression (`COMPRESSIONS`), so float32 values round-trip
bit for bit: uncompressed for flow, ZIP for depth. Flow's low mantissa bits are noise that ZIP spends its
time on: on a 640×480 flow of complex-S4T4 ZIP takes 23 ms for 1292 kB (15 ms, 637-762 kB on the plain
sequences), PIZ 31 ms for 1213 kB, ZIPS 23 ms for 1775 kB, RLE 5 ms and none 2 ms for 2466 kB, the size
of the .flo file. Depth is smooth: ZIP takes 5 ms for 81 kB, PIZ 11 ms for 335 kB, none 1 ms for 1237 kB.
ZSTD and HTJ2K, smaller still, need OpenEXR 3.4 or later to read.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import OpenEXR
import torch

from torchflow.errors import UserError
from torchflow.io.arrays import float_array
from torchflow.io.atomic import atomic_path

__all__ = [
    "COMPRESSIONS",
    "read_exr",
    "read_exr_depth",
    "read_exr_flow",
    "write_exr",
    "write_exr_depth",
    "write_exr_flow",
]

_MAGIC = b"v/1\x01"

COMPRESSIONS = {
    "none": OpenEXR.NO_COMPRESSION,
    "rle": OpenEXR.RLE_COMPRESSION,
    "zips": OpenEXR.ZIPS_COMPRESSION,
    "zip": OpenEXR.ZIP_COMPRESSION,
    "piz": OpenEXR.PIZ_COMPRESSION,
}
"""The lossless OpenEXR compressions every OpenEXR reader since 1.x decodes, by name."""


def read_exr(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """Read every channel of a single-part OpenEXR file.

    Args:
        path: the .exr file; HALF and FLOAT channels are read, UINT or subsampled channels raise `ValueError`.

    Returns:
        Channel name -> (H, W) float32 CPU tensor (HALF widened exactly), names as in the file ("R", "Z").

    Example:
        >>> channels = read_exr("frame_0001.exr")  # doctest: +SKIP
    """
    path = Path(path)
    with open(path, "rb") as file:
        magic = file.read(len(_MAGIC))
    if magic != _MAGIC:
        raise UserError(f"{path}: not an OpenEXR file (starts with {magic!r})")
    try:
        exr = OpenEXR.File(str(path), separate_channels=True)
    except RuntimeError as error:
        raise UserError(f"{path}: cannot read OpenEXR file: {error}") from error
    if not exr.parts:  # the bindings report unreadable pixel data as a file with no parts
        raise UserError(f"{path}: OpenEXR pixel data is truncated or corrupt")
    if len(exr.parts) > 1:
        raise UserError(f"{path}: multi-part OpenEXR ({len(exr.parts)} parts) is not supported")
    channels = {}
    for name, channel in exr.parts[0].channels.items():
        if channel.pixels.dtype not in (np.float16, np.float32):
            kind = channel.type().name
            raise UserError(f"{path}: channel {name!r} is {kind}; only HALF and FLOAT channels are read")
        if channel.xSampling != 1 or channel.ySampling != 1:
            raise UserError(f"{path}: channel {name!r} is subsampled, which is not supported")
        channels[name] = torch.from_numpy(channel.pixels.astype(np.float32))
    return channels


def write_exr(
    path: str | os.PathLike, channels: Mapping[str, torch.Tensor], compression: str = "zip"
) -> None:
    """Write named (H, W) channels as a float32 OpenEXR file, atomically.

    Args:
        path: the file to write.
        channels: channel name -> (H, W) floating-point tensor on any device, all the same shape; cast to
            float32. At least one.
        compression: a key of `COMPRESSIONS`.

    Example:
        >>> write_exr("frame_0001.exr", {"u": flow[0], "v": flow[1], "Z": depth})  # doctest: +SKIP
    """
    if compression not in COMPRESSIONS:
        raise UserError(f"compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}")
    if not channels:
        raise UserError("channels must hold at least one channel")
    arrays = {}
    for name, value in channels.items():
        if not isinstance(name, str) or not name:
            raise UserError(f"channel names must be non-empty strings, got {name!r}")
        arrays[name] = float_array(value, f"channels[{name!r}]")
    shapes = {name: array.shape for name, array in arrays.items()}
    if len(set(shapes.values())) > 1:
        raise UserError(f"channels must all have the same shape (H, W), got {shapes}")
    with atomic_path(path) as tmp:
        # a fresh header each time: OpenEXR.File fills the dict it is given (dataWindow, ...) in place
        header = {"compression": COMPRESSIONS[compression], "type": OpenEXR.scanlineimage}
        OpenEXR.File(header, arrays).write(str(tmp))


def read_exr_flow(path: str | os.PathLike) -> torch.Tensor:
    """Read flow from the "u" and "v" channels of an OpenEXR file: (2, H, W) float32, u then v."""
    channels = read_exr(path)
    if "u" not in channels or "v" not in channels:
        raise UserError(f"{path}: flow needs channels 'u' and 'v', the file has {sorted(channels)}")
    return torch.stack((channels["u"], channels["v"]))


def write_exr_flow(path: str | os.PathLike, flow: torch.Tensor, compression: str = "none") -> None:
    """Write (2, H, W) flow (channel 0 = u, 1 = v) as OpenEXR channels "u" and "v", float32, atomically;
    uncompressed unless `compression` names another of `COMPRESSIONS`."""
    array = float_array(flow, "flow", channels=2)
    write_exr(path, {"u": array[0], "v": array[1]}, compression)


def read_exr_depth(path: str | os.PathLike) -> torch.Tensor:
    """Read depth from the "Z" channel of an OpenEXR file: (H, W) float32."""
    channels = read_exr(path)
    if "Z" not in channels:
        raise UserError(f"{path}: depth needs channel 'Z', the file has {sorted(channels)}")
    return channels["Z"]


def write_exr_depth(path: str | os.PathLike, depth: torch.Tensor, compression: str = "zip") -> None:
    """Write (H, W) depth as OpenEXR channel "Z", float32, atomically; ZIP-compressed unless `compression`
    names another of `COMPRESSIONS`."""
    write_exr(path, {"Z": float_array(depth, "depth")}, compression)
