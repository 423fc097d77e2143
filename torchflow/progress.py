"""Progress reporting on stderr for long commands (export, evaluate)."""

from __future__ import annotations

import sys

__all__ = ["progress"]


class _Lines:
    """The fallback without tqdm: one "desc: k/total label" line on stderr per update."""

    def __init__(self, total: int, enabled: bool, desc: str):
        self.total, self.enabled, self.desc = total, enabled, desc
        self.done, self.label = 0, ""

    def set_postfix_str(self, label: str) -> None:
        self.label = label

    def update(self, n: int = 1) -> None:
        self.done += n
        if self.enabled:
            print(f"{self.desc}: {self.done}/{self.total} {self.label}", file=sys.stderr, flush=True)

    def close(self) -> None:
        pass


def progress(total: int, enabled: bool, *, desc: str, unit: str):
    """A tqdm bar on stderr when tqdm is importable, else an object printing "desc: k/total label" lines.

    Both offer `update(n)`, `set_postfix_str(label)` and `close()`.
    """
    try:
        from tqdm import tqdm
    except ImportError:
        tqdm = None
    if tqdm is not None:
        return tqdm(total=total, file=sys.stderr, disable=not enabled, unit=unit, desc=desc)
    return _Lines(total, enabled, desc)
