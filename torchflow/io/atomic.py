"""Atomic file writes: a reader never finds a half-written file under the final name.

A file being written lives under a temporary name in the same folder, `.<name>.torchflow-<8 hex>.tmp`,
until it is renamed to `<name>`. A process killed before the rename (kill -9, power loss) leaves that
temporary file behind; `temporary_target` recognises torchflow's own temporary names, and only them, so
that a tool resuming the work (`torchflow export --resume`) can remove its leftovers and nobody else's.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
from collections.abc import Iterator
from pathlib import Path

from torchflow.errors import MissingFileError

__all__ = ["TEMPORARY_MARK", "atomic_path", "temporary_name", "temporary_target", "write_bytes_atomic"]

TEMPORARY_MARK = ".torchflow-"
"""What sets torchflow's temporary names apart: `.<name>.torchflow-<8 hex>.tmp`."""
_TEMPORARY = re.compile(r"^\.(?P<name>.+)" + re.escape(TEMPORARY_MARK) + r"[0-9a-f]{8}\.tmp$")


def temporary_name(path: str | os.PathLike) -> Path:
    """A fresh temporary path for `path`: `.<name>.torchflow-<8 random hex digits>.tmp` in the same folder."""
    path = Path(path)
    return path.with_name(f".{path.name}{TEMPORARY_MARK}{secrets.token_hex(4)}.tmp")


def temporary_target(path: str | os.PathLike) -> Path | None:
    """The final path a torchflow temporary file was to be renamed to, or None if `path` is not one.

    Example:
        >>> temporary_target("out/.frame_0001.flo.torchflow-0a1b2c3d.tmp").as_posix()
        'out/frame_0001.flo'
        >>> temporary_target("out/.frame_0001.flo.swp") is None
        True
    """
    path = Path(path)
    match = _TEMPORARY.match(path.name)
    return path.with_name(match.group("name")) if match else None


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to `path`; rename it to `path` on success, remove it on any error.

    The temporary file lives in the same folder, so the final `os.replace` is a rename within one file
    system (atomic on POSIX and Windows); its name (`temporary_name`) starts with a dot and ends in
    `.tmp`, so globs such as `*.flo` skip files still being written. An existing file at `path` stays
    untouched until the rename.

    Args:
        path: the final file name.

    Yields:
        The temporary path, already created (empty), for the caller or a library to write to.

    Example:
        >>> with atomic_path("flow.flo") as tmp:  # doctest: +SKIP
        ...     tmp.write_bytes(data)
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise MissingFileError(errno.ENOENT, "no such folder to write into", str(path.parent))
    tmp = temporary_name(path)
    # reserve the name exclusively; unlike tempfile.mkstemp (mode 0600) this honours the umask
    open(tmp, "xb").close()
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` to `path` atomically (see `atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
