"""Atomic file writes: a reader never finds a half-written file under the final name."""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
from collections.abc import Iterator
from pathlib import Path

from torchflow.errors import MissingFileError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to `path`; rename it to `path` on success, remove it on any error.

    The temporary file lives in the same folder, so the final `os.replace` is a rename within one file
    system (atomic on POSIX and Windows); its name starts with a dot and ends in `.tmp`, so globs such as
    `*.flo` skip files still being written. An existing file at `path` stays untouched until the rename.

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
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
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
