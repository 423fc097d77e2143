"""PNG writer and reader for 8- and 16-bit grey, RGB and RGBA, after the PNG specification (ISO/IEC 15948).

The writer filters every row with the specification's Up filter (type 2: each byte minus the byte above)
in numpy and deflates the rows with the standard library's zlib at `COMPRESSION_LEVEL`; both release
Python's global lock, so a thread that writes PNGs leaves the other threads running.

The reader goes through kornia_rs (Rust `png` crate). Its decoder needs the colour type and size up
front, so the reader parses the IHDR chunk itself first, and refuses a header that claims more pixels than
`MAX_DECODED_BYTES` or than the file's compressed data can hold: kornia_rs would otherwise try to allocate
the claimed size and, failing, panic.
"""

from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import kornia_rs.io
import numpy as np

from torchflow.errors import UserError
from torchflow.io.atomic import atomic_path

__all__ = [
    "COMPRESSION_LEVEL",
    "DEFLATE_MAX_RATIO",
    "MAX_DECODED_BYTES",
    "PngHeader",
    "decode_png",
    "encode_png",
    "png_header",
    "read_png",
    "write_png",
]

COMPRESSION_LEVEL = 1
"""zlib level of the writer; zlib takes nearly all of the writing time. On complex-S4T4 at 640×480 (CPU
time): an image 10.0 ms for 302 kB, a flow colour image 4.1 ms for 96 kB, a KITTI flow 6.4 ms for 142 kB;
level 2 takes 11.6, 4.7 and 6.9 ms for 290, 89 and 134 kB, level 6 51, 21 and 25 ms for 251, 60 and 87 kB.
With the Sub or Average filter the files are larger than with Up; Paeth's are 5-10 % smaller but it takes
7-18 ms to compute in numpy. In an export the PNGs are ~12 % of the bytes, the flows most of the rest."""

MAX_DECODED_BYTES = 1 << 30
"""Largest decoded image the reader accepts: 1 GiB, e.g. a 16-bit RGBA image of 16384×8192 pixels."""

DEFLATE_MAX_RATIO = 1032
"""Most bytes one byte of DEFLATE data can expand to (a 258-byte match coded in two bits)."""

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 6: 4}  # PNG colour type (grey, RGB, RGBA) -> channels
_COLOUR_TYPES = {channels: colour_type for colour_type, channels in _CHANNELS.items()}
_KORNIA_MODES = {1: "mono", 3: "rgb", 4: "rgba"}
_COLOUR_NAMES = {0: "grey", 2: "RGB", 3: "palette", 4: "grey+alpha", 6: "RGBA"}


@dataclass(frozen=True)
class PngHeader:
    """The IHDR fields that decide how a PNG decodes."""

    width: int
    height: int
    bit_depth: int
    colour_type: int

    def describe(self) -> str:
        """E.g. '16-bit RGB'."""
        colour = _COLOUR_NAMES.get(self.colour_type, f"colour type {self.colour_type}")
        return f"{self.bit_depth}-bit {colour}"


def png_header(data: bytes, source: str | os.PathLike) -> PngHeader:
    """Parse the signature and IHDR chunk of PNG bytes; `source` names the file in errors."""
    if data[:8] != _SIGNATURE:
        raise UserError(f"{source}: not a PNG file (starts with {data[:8]!r})")
    if len(data) < 33 or data[8:16] != b"\x00\x00\x00\x0dIHDR":
        raise UserError(f"{source}: truncated or malformed PNG header")
    width, height, bit_depth, colour_type = struct.unpack(">IIBB", data[16:26])
    return PngHeader(width, height, bit_depth, colour_type)


def _compressed_bytes(data: bytes) -> int:
    """Bytes of IDAT payload in PNG bytes; a chunk cut short by the end of the file counts what is there."""
    total, offset = 0, len(_SIGNATURE)
    while offset + 8 <= len(data):
        length, tag = struct.unpack(">I4s", data[offset : offset + 8])
        if tag == b"IDAT":
            total += min(length, len(data) - offset - 8)
        elif tag == b"IEND":
            break
        offset += 12 + length  # length, tag, payload, CRC
    return total


def _check_size(data: bytes, header: PngHeader, channels: int, source: str | os.PathLike) -> None:
    """Refuse a header whose pixels exceed `MAX_DECODED_BYTES` or what the compressed data can hold."""
    claim = f"{source}: the PNG header claims {header.width}×{header.height} {header.describe()}"
    if header.width == 0 or header.height == 0:
        raise UserError(f"{claim}, an empty image, which PNG does not allow")
    decoded = header.width * header.height * channels * header.bit_depth // 8
    if decoded > MAX_DECODED_BYTES:
        raise UserError(f"{claim}, {decoded} bytes decoded, over the limit of {MAX_DECODED_BYTES} bytes")
    compressed = _compressed_bytes(data)
    if decoded > compressed * DEFLATE_MAX_RATIO:
        raise UserError(
            f"{claim}, {decoded} bytes decoded, but its {compressed} bytes of image data "
            f"hold at most {compressed * DEFLATE_MAX_RATIO}; the file is truncated or corrupt"
        )


def _is_rust_panic(error: BaseException) -> bool:
    """True for pyo3's PanicException (a BaseException, not importable), raised by a panic in kornia_rs."""
    kind = type(error)
    return kind.__module__ == "pyo3_runtime" and kind.__name__ == "PanicException"


def decode_png(data: bytes, source: str | os.PathLike) -> np.ndarray:
    """Decode PNG bytes (see `read_png`); `source` names the file in errors."""
    header = png_header(data, source)
    # kornia_rs would hand back palette indices as if they were grey values: refuse instead
    if header.colour_type not in _CHANNELS or header.bit_depth not in (8, 16):
        raise UserError(
            f"{source}: {header.describe()} PNG is not supported; "
            "torchflow reads 8- and 16-bit grey, RGB and RGBA"
        )
    channels = _CHANNELS[header.colour_type]
    _check_size(data, header, channels, source)
    decode = kornia_rs.io.decode_image_png_u16 if header.bit_depth == 16 else kornia_rs.io.decode_image_png_u8
    try:
        image = decode(data, (header.height, header.width), _KORNIA_MODES[channels])
    except Exception as error:  # kornia_rs raises a bare Exception for corrupt or truncated data
        raise UserError(f"{source}: cannot decode {header.describe()} PNG: {error}") from error
    except BaseException as error:
        if not _is_rust_panic(error):
            raise
        message = f"{source}: cannot decode {header.describe()} PNG: kornia_rs panicked: {error}"
        raise UserError(message) from error
    return image[:, :, 0] if channels == 1 else image


def read_png(path: str | os.PathLike) -> np.ndarray:
    """Read an 8- or 16-bit grey, RGB or RGBA PNG (interlaced or not).

    Args:
        path: the PNG file.

    Returns:
        A numpy array, uint8 or uint16 as stored, of shape (H, W) for grey or (H, W, C) with channels in
        file order (R, G, B[, A]). Palette, grey+alpha and sub-8-bit PNGs raise `ValueError`, and so does
        a header claiming more than `MAX_DECODED_BYTES` or more than the file's data can hold.

    Example:
        >>> image = read_png("frame_0000.png")  # doctest: +SKIP
    """
    path = Path(path)
    return decode_png(path.read_bytes(), path)


def _chunk(tag: bytes, data: bytes) -> bytes:
    crc = zlib.crc32(data, zlib.crc32(tag))  # of tag and data, without joining them
    return b"".join((struct.pack(">I", len(data)), tag, data, struct.pack(">I", crc & 0xFFFFFFFF)))


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an image (see `write_png`), every row Up-filtered, deflated at `COMPRESSION_LEVEL`."""
    array = np.asarray(image)
    if array.dtype not in (np.uint8, np.uint16):
        raise UserError(f"image must be uint8 or uint16, got {array.dtype}")
    if array.ndim == 2:
        array = array[:, :, None]
    if array.ndim != 3 or array.shape[2] not in _COLOUR_TYPES or array.shape[0] == 0 or array.shape[1] == 0:
        raise UserError(f"image must have shape (H, W) or (H, W, C) with C in 1, 3, 4, got {image.shape}")
    height, width, channels = array.shape
    bit_depth = 8 * array.itemsize
    samples = array.astype(">u2") if bit_depth == 16 else np.ascontiguousarray(array)  # 16-bit: big-endian
    rows = samples.reshape(height, -1).view(np.uint8)
    scanlines = np.empty((height, 1 + rows.shape[1]), np.uint8)  # H × (filter type, the row's bytes)
    scanlines[:, 0] = 2  # Up
    scanlines[0, 1:] = rows[0]  # the row above the first is zeros
    np.subtract(rows[1:], rows[:-1], out=scanlines[1:, 1:])  # modulo 256, as the filter is defined
    header = struct.pack(">IIBBBBB", width, height, bit_depth, _COLOUR_TYPES[channels], 0, 0, 0)
    data = zlib.compress(scanlines, COMPRESSION_LEVEL)
    return b"".join((_SIGNATURE, _chunk(b"IHDR", header), _chunk(b"IDAT", data), _chunk(b"IEND", b"")))


def write_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write an image as PNG, atomically (see `torchflow.io.atomic`).

    Args:
        path: the file to write; its folder must exist.
        image: an (H, W) or (H, W, C) uint8 or uint16 array, C in 1, 3, 4 (grey, RGB, RGBA), H, W > 0;
            stored as 8- or 16-bit PNG like its dtype.

    Example:
        >>> write_png("mask.png", np.zeros((48, 64), np.uint8))  # doctest: +SKIP
    """
    data = encode_png(image)
    with atomic_path(path) as tmp:
        try:
            tmp.write_bytes(data)
        except OSError as error:  # named after the temporary file: name the one being written instead
            raise OSError(error.errno, f"{path}: cannot write PNG: {error.strerror or error}") from error
