"""Vertex animations from files: `times` and `verts` arrays in a NumPy .npz archive.

`load_vertex_animation(path)` reads `times` (K,) strictly increasing seconds and `verts` (K, V, 3)
object-frame vertex positions in the order of the mesh's vertices, into a `VertexAnimation` (linear
between keys, held outside them). Every error names the file and the array.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

from torchflow.errors import MissingFileError, UserError
from torchflow.scene.deformation import VertexAnimation

__all__ = ["VERTEX_ANIMATION_ARRAYS", "load_vertex_animation"]

VERTEX_ANIMATION_ARRAYS = ("times", "verts")


def load_vertex_animation(path: str | os.PathLike) -> VertexAnimation:
    """Read a vertex animation .npz file.

    Raises:
        FileNotFoundError: (a `UserError` too) the file does not exist.
        UserError: not an .npz archive, an array missing, of the wrong shape or kind, NaN or Inf, or
            times not strictly increasing; the message names the file and the array.
    """
    file = Path(path)
    if not file.is_file():
        raise MissingFileError(f"vertex animation file {str(file)!r} not found")
    try:
        with np.load(file, allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files if name in VERTEX_ANIMATION_ARRAYS}
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        raise UserError(f"vertex animation file {str(file)!r}: not a NumPy .npz archive ({err})") from None
    where = f"vertex animation file {str(file)!r}"
    for name in VERTEX_ANIMATION_ARRAYS:
        if name not in arrays:
            raise UserError(
                f"{where}: no array {name!r} (expected arrays 'times' (K,) and 'verts' (K, V, 3))"
            )
        if arrays[name].dtype.kind not in "fiu":
            raise UserError(f"{where}: array {name!r} must be numbers, got dtype {arrays[name].dtype}")
    times, verts = arrays["times"].astype(np.float64), arrays["verts"].astype(np.float64)
    if times.ndim != 1 or times.size < 1:
        raise UserError(f"{where}: array 'times' must have shape (K,) with K >= 1, got {times.shape}")
    if verts.ndim != 3 or verts.shape[0] != times.size or verts.shape[2] != 3:
        raise UserError(
            f"{where}: array 'verts' must have shape (K, V, 3) with K = {times.size}, got {verts.shape}"
        )
    if not np.isfinite(times).all() or (np.diff(times) <= 0).any():
        raise UserError(
            f"{where}: array 'times' must be finite and strictly increasing, got {times.tolist()}"
        )
    if not np.isfinite(verts).all():
        bad = np.argwhere(~np.isfinite(verts))[0]
        raise UserError(f"{where}: array 'verts' has NaN or Inf (key {bad[0]}, vertex {bad[1]})")
    return VertexAnimation(times, verts)
