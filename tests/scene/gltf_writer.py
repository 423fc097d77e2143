"""A small glTF 2.0 writer for test fixtures: accessors packed into one buffer (optionally interleaved
with a byteStride), written as .glb, as .gltf with a data URI, or as .gltf with a .bin file."""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np

__all__ = ["Buffer", "write"]

COMPONENTS = {np.dtype("<i1"): 5120, np.dtype("<u1"): 5121, np.dtype("<i2"): 5122, np.dtype("<u2"): 5123,
              np.dtype("<u4"): 5125, np.dtype("<f4"): 5126}  # fmt: skip
TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


class Buffer:
    """Bytes and the bufferViews and accessors that describe them."""

    def __init__(self):
        self.data, self.views, self.accessors = bytearray(), [], []

    def _accessor(self, view: int, array: np.ndarray, offset: int = 0, **extra) -> int:
        flat = array.reshape(len(array), -1)
        accessor = {"bufferView": view, "componentType": COMPONENTS[array.dtype], "count": len(array),
                    "type": TYPES[flat.shape[1]], **extra}  # fmt: skip
        if offset:
            accessor["byteOffset"] = offset
        if array.dtype.kind == "f" and flat.shape[1] in (1, 3):
            accessor["min"], accessor["max"] = flat.min(0).tolist(), flat.max(0).tolist()
        self.accessors.append(accessor)
        return len(self.accessors) - 1

    def _view(self, raw: bytes, stride: int | None = None) -> int:
        self.data += b"\0" * (-len(self.data) % 4)
        view = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(raw)}
        if stride:
            view["byteStride"] = stride
        self.data += raw
        self.views.append(view)
        return len(self.views) - 1

    def add(self, array, dtype="<f4", **extra) -> int:
        """One tightly packed accessor of `array` ((N,) or (N, C)) stored as `dtype`."""
        array = np.ascontiguousarray(np.asarray(array).astype(dtype))
        return self._accessor(self._view(array.tobytes()), array, **extra)

    def interleaved(self, arrays, dtypes, **extra) -> list[int]:
        """Accessors of several (N, C) arrays interleaved element by element in one strided bufferView
        (each element padded to 4 bytes)."""
        arrays = [np.asarray(a).astype(d).reshape(len(a), -1) for a, d in zip(arrays, dtypes, strict=True)]
        sizes = [a.itemsize * a.shape[1] for a in arrays]
        padded = [s + (-s % 4) for s in sizes]
        stride = sum(padded)
        rows = bytearray()
        for n in range(len(arrays[0])):
            for a, s, p in zip(arrays, sizes, padded, strict=True):
                rows += a[n].tobytes() + b"\0" * (p - s)
        view = self._view(bytes(rows), stride)
        offsets = np.cumsum([0, *padded[:-1]])
        return [self._accessor(view, a, int(o), **extra) for a, o in zip(arrays, offsets, strict=True)]


def write(path: Path, header: dict, buffer: Buffer, kind: str = "glb") -> Path:
    """Write `header` (without accessors, bufferViews, buffers) with `buffer` as kind "glb", "data"
    (.gltf with a base64 data URI) or "bin" (.gltf with `<stem>.bin` next to it)."""
    data = bytes(buffer.data) + b"\0" * (-len(buffer.data) % 4)
    header = {
        "asset": {"version": "2.0"},
        **header,
        "accessors": buffer.accessors,
        "bufferViews": buffer.views,
    }
    path = Path(path)
    if kind == "glb":
        header["buffers"] = [{"byteLength": len(data)}]
        text = json.dumps(header).encode()
        text += b" " * (-len(text) % 4)
        total = 28 + len(text) + len(data)
        path.write_bytes(struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<II", len(text), 0x4E4F534A)
                         + text + struct.pack("<II", len(data), 0x004E4942) + data)  # fmt: skip
    elif kind == "data":
        uri = "data:application/octet-stream;base64," + base64.b64encode(data).decode()
        header["buffers"] = [{"byteLength": len(data), "uri": uri}]
        path.write_text(json.dumps(header))
    else:
        path.with_suffix(".bin").write_bytes(data)
        header["buffers"] = [{"byteLength": len(data), "uri": path.with_suffix(".bin").name}]
        path.write_text(json.dumps(header))
    return path
