"""glTF 2.0 files at the byte level: the JSON and binary buffers of a .gltf (with .bin files or data URIs)
or .glb, and typed accessors read from them.

`read_gltf(path)` gives a `GltfFile`; `GltfFile.accessor(index, where)` reads one accessor as a numpy
array, as glTF 2.0 defines it ("Binary data storage"): the bufferView's byteOffset plus the accessor's,
the componentType, byteStride between elements (tightly packed when absent), and `normalized` integers
mapped to [0, 1] (unsigned) or [-1, 1] (signed, c / max clamped at -1). Sparse accessors are refused.
"""

from __future__ import annotations

import base64
import json
import os
import struct
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torchflow.errors import MissingFileError, UserError

__all__ = ["COMPONENT_TYPES", "ELEMENT_SIZES", "GltfFile", "read_gltf"]

COMPONENT_TYPES = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
"""glTF componentType -> the little-endian numpy dtype it stores."""
ELEMENT_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
"""glTF accessor type -> components per element."""
_GLB_MAGIC, _JSON_CHUNK, _BIN_CHUNK = b"glTF", 0x4E4F534A, 0x004E4942


@dataclass(frozen=True)
class GltfFile:
    """A glTF file's JSON (`header`) and its buffers' bytes, in the order of `header["buffers"]`."""

    path: Path
    header: dict
    buffers: tuple[bytes, ...]

    def error(self, where: str, problem: str) -> UserError:
        """A UserError naming the file and the JSON key path `where`."""
        return UserError(f"mesh file {str(self.path)!r}: {where}: {problem}")

    def entry(self, kind: str, index, where: str) -> dict:
        """`header[kind][index]`, or a UserError naming `where` when there is no such entry."""
        entries = self.header.get(kind, [])
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(entries):
            raise self.error(where, f"refers to {kind}[{index!r}], but the file has {len(entries)} {kind}")
        return entries[index]

    def accessor(self, index, where: str) -> np.ndarray:
        """(count, components) array of accessor `index`: float64 for floats and normalized integers,
        int64 for other integers.

        Args:
            index: the accessor's index.
            where: the JSON key that refers to it (for errors), e.g. "skins[0].inverseBindMatrices".
        """
        accessor = self.entry("accessors", index, where)
        where = f"{where} (accessors[{index}])"
        if "sparse" in accessor:
            raise self.error(where, "sparse accessors are not read")
        dtype = COMPONENT_TYPES.get(accessor.get("componentType"))
        size = ELEMENT_SIZES.get(accessor.get("type"))
        count = accessor.get("count")
        if (
            dtype is None
            or size is None
            or isinstance(count, bool)
            or not isinstance(count, int)
            or count < 0
        ):
            raise self.error(where, f"expected a componentType, type and count, got {accessor}")
        if size in (4, 9) and accessor["type"] != "VEC4" and dtype.itemsize < 4:
            raise self.error(where, f"{accessor['type']} of {dtype.itemsize}-byte components is not read")
        if "bufferView" not in accessor:
            values = np.zeros((count, size), dtype)
        else:
            values = self._elements(accessor, dtype, size, count, where)
        if dtype.kind == "f":
            return values.astype(np.float64)
        if accessor.get("normalized", False):
            top = float(np.iinfo(dtype).max)
            return np.maximum(values.astype(np.float64) / top, -1.0)
        return values.astype(np.int64)

    def _elements(self, accessor: dict, dtype: np.dtype, size: int, count: int, where: str) -> np.ndarray:
        view_index = accessor["bufferView"]
        view = self.entry("bufferViews", view_index, f"{where}.bufferView")
        data = self.buffers[self._buffer_index(view, view_index)]
        item = dtype.itemsize * size
        stride = view.get("byteStride") or item
        start = view.get("byteOffset", 0) + accessor.get("byteOffset", 0)
        end = view.get("byteOffset", 0) + view.get("byteLength", 0)
        if stride < item or start % dtype.itemsize or stride % dtype.itemsize:
            raise self.error(where, f"byteStride {stride} / byteOffset {start} do not fit {size} x {dtype}")
        if count and (start + stride * (count - 1) + item > min(end, len(data))):
            raise self.error(
                where,
                f"{count} elements of {item} bytes (stride {stride}) run past bufferViews[{view_index}]",
            )
        if count == 0:
            return np.zeros((0, size), dtype)
        elements = np.ndarray(
            (count, size), dtype, buffer=data, offset=start, strides=(stride, dtype.itemsize)
        )
        return elements.copy()

    def _buffer_index(self, view: dict, view_index: int) -> int:
        index = view.get("buffer")
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(self.buffers):
            raise self.error(f"bufferViews[{view_index}].buffer", f"no buffer {index!r}")
        return index


def read_gltf(path: str | os.PathLike) -> GltfFile:
    """Read a .gltf (JSON with buffers in .bin files next to it or in data URIs) or a .glb file.

    Raises:
        FileNotFoundError: (a `UserError` too) the file or a buffer file it names does not exist.
        UserError: not valid glTF 2.0 JSON or GLB, or a buffer shorter than its byteLength; the message
            names the file and the key.
    """
    file = Path(path)
    if not file.is_file():
        raise MissingFileError(f"mesh file {str(file)!r} not found")
    data = file.read_bytes()
    chunk = None
    if data[:4] == _GLB_MAGIC:
        header, chunk = _glb(file, data)
    else:
        try:
            header = json.loads(data.decode("utf-8-sig"))
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise UserError(f"mesh file {str(file)!r}: not glTF JSON nor GLB ({err})") from None
    if not isinstance(header, dict):
        raise UserError(f"mesh file {str(file)!r}: the glTF JSON is not an object")
    buffers = []
    for k, buffer in enumerate(header.get("buffers", [])):
        blob = _buffer(file, buffer, k, chunk)
        if len(blob) < buffer.get("byteLength", 0):
            raise UserError(
                f"mesh file {str(file)!r}: buffers[{k}]: {len(blob)} bytes, byteLength says "
                f"{buffer['byteLength']}"
            )
        buffers.append(blob)
    return GltfFile(file, header, tuple(buffers))


def _glb(file: Path, data: bytes) -> tuple[dict, bytes | None]:
    """The JSON and the binary chunk of a GLB file (glTF 2.0 "Binary glTF Layout")."""
    if len(data) < 20:
        raise UserError(f"mesh file {str(file)!r}: a GLB file of {len(data)} bytes is too short")
    _, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise UserError(f"mesh file {str(file)!r}: GLB version {version}; only glTF 2.0 is read")
    chunks, offset = {}, 12
    while offset + 8 <= min(length, len(data)):
        size, kind = struct.unpack_from("<II", data, offset)
        chunks.setdefault(kind, data[offset + 8 : offset + 8 + size])
        offset += 8 + size
    if _JSON_CHUNK not in chunks:
        raise UserError(f"mesh file {str(file)!r}: the GLB file has no JSON chunk")
    try:
        header = json.loads(chunks[_JSON_CHUNK].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise UserError(f"mesh file {str(file)!r}: the GLB's JSON chunk is not JSON ({err})") from None
    return header, chunks.get(_BIN_CHUNK)


def _buffer(file: Path, buffer: dict, index: int, chunk: bytes | None) -> bytes:
    uri = buffer.get("uri")
    if uri is None:
        if index != 0 or chunk is None:
            raise UserError(f"mesh file {str(file)!r}: buffers[{index}] has no uri and no GLB binary chunk")
        return chunk
    if uri.startswith("data:"):
        head, _, payload = uri.partition(",")
        if not head.endswith(";base64"):
            raise UserError(f"mesh file {str(file)!r}: buffers[{index}].uri: only base64 data URIs are read")
        try:
            return base64.b64decode(payload, validate=True)
        except ValueError as err:
            raise UserError(f"mesh file {str(file)!r}: buffers[{index}].uri: bad base64 ({err})") from None
    target = file.parent / urllib.parse.unquote(uri)
    if not target.is_file():
        raise MissingFileError(f"mesh file {str(file)!r}: buffers[{index}].uri {str(target)!r} not found")
    return target.read_bytes()
