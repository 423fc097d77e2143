"""What every evaluation shares (`evaluate`, `evaluate_stereo`, `evaluate_factors`, `folder`): resolving
methods, timing a call, the one-line failure of a method, the warm-up call, progress, NaN-aware means and
medians, CSV bytes and the machine note of the reports."""

from __future__ import annotations

import contextlib
import csv
import functools
import io
import math
import os
import platform
import statistics
import sys
import time
import traceback
from pathlib import Path

import torch
import torch.nn.functional as F

from torchflow.errors import UserError
from torchflow.methods import Method, StereoMethod
from torchflow.progress import progress

__all__ = [
    "WARMUP_SIZE",
    "call",
    "csv_bytes",
    "failure_line",
    "machine",
    "median",
    "moving_ids",
    "nanmean",
    "progress_bar",
    "resolve_methods",
    "say",
    "timed",
    "warm_up",
]

WARMUP_SIZE = (48, 64)
"""(H, W) of a method's untimed warm-up call."""

progress_bar = functools.partial(progress, desc="evaluate", unit="run")
"""`progress_bar(total, enabled)`: the evaluations' progress bar (`torchflow.progress.progress`)."""


def resolve_methods(methods, lookup, name: str = "methods", kind: str = "method") -> list:
    """`methods` as a non-empty list of methods: each name through `lookup` (`get_method`,
    `get_stereo_method`), each `Method` or `StereoMethod` as it is.

    Args:
        methods: a sequence of names and methods.
        lookup: name -> method (raises a UserError for an unknown name).
        name: the argument's name in the caller's messages.
        kind: "method" or "stereo method", for the message naming one whose modules are missing.

    Raises:
        UserError: `methods` is a string or empty; a method's modules are not installed.
    """
    if isinstance(methods, str):
        raise UserError(f"{name} must be a sequence of method names, got the string {methods!r}")
    resolved = [m if isinstance(m, Method | StereoMethod) else lookup(m) for m in methods]
    if not resolved:
        raise UserError(f"{name} is empty; give at least one {kind} (a registered name or a {kind} object)")
    for method in resolved:
        missing = method.missing()
        if missing:
            raise UserError(f'{kind} {method.name!r} needs {", ".join(missing)}: pip install -e ".[eval]"')
    return resolved


def moving_ids(scene) -> tuple[int, ...]:
    """The object ids of `scene`'s objects whose trajectory moves (the metrics' moving region)."""
    return tuple(obj.object_id for obj in scene.objects if obj.trajectory.moving)


def timed(method, image1: torch.Tensor, image2: torch.Tensor) -> tuple[torch.Tensor, float]:
    """(`method(image1, image2)` under no_grad, its wall-clock seconds), CUDA synchronised around it."""
    cuda = image1.device.type == "cuda"
    if cuda:
        torch.cuda.synchronize(image1.device)
    start = time.perf_counter()
    with torch.no_grad():
        result = method(image1, image2)
    if cuda:
        torch.cuda.synchronize(image1.device)
    return result, time.perf_counter() - start


def failure_line(method, sequence: str, k: int, error: Exception) -> str:
    """One line naming the method, the pair and the error, with the innermost line outside torchflow."""
    package = str(Path(__file__).resolve().parents[1])
    frames = [f for f in traceback.extract_tb(error.__traceback__) if not f.filename.startswith(package)]
    where = f" (at {frames[-1].filename}:{frames[-1].lineno})" if frames else ""
    message = " ".join(str(error).split())  # one line, whatever the exception holds
    return f"method {method.name!r} failed on {sequence} pair {k}: {type(error).__name__}: {message}{where}"


def call(method, sequence: str, k: int, first: torch.Tensor, second: torch.Tensor):
    """`method(first, second)` on pair k of `sequence`: (result, seconds, "") or, where it raises,
    (None, NaN, its `failure_line`)."""
    try:
        result, seconds = timed(method, first, second)
    except Exception as error:
        return None, math.nan, failure_line(method, sequence, k, error)
    return result, seconds, ""


def warm_up(method, pair: dict) -> None:
    """One untimed call on the pair's images shrunk to `WARMUP_SIZE` (library loading and first-call
    set-up are not timed); an error is left to the timed call, which reports it naming the pair."""
    small = [F.interpolate(pair[key][None], size=WARMUP_SIZE, mode="area")[0] for key in ("image1", "image2")]
    with contextlib.suppress(Exception):
        timed(method, *small)


def say(bar, line: str) -> None:
    """A line on stderr that does not break a tqdm bar."""
    if hasattr(bar, "write"):
        bar.write(line, file=sys.stderr)
    else:
        print(line, file=sys.stderr, flush=True)


def nanmean(values) -> float:
    """The mean of the values that are not NaN (NaN when there are none)."""
    finite = [v for v in values if not math.isnan(v)]
    return sum(finite) / len(finite) if finite else math.nan


def median(values) -> float:
    """The median of the values that are not NaN (NaN when there are none): robust to a run time slowed
    by a busy host."""
    finite = [v for v in values if not math.isnan(v)]
    return statistics.median(finite) if finite else math.nan


def _format(value) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def csv_bytes(rows: list[dict]) -> bytes:
    """`rows` (dicts with the keys of the first) as CSV bytes, floats to 6 significant digits; b"" for
    no rows."""
    buffer = io.StringIO()
    if rows:
        writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows({key: _format(value) for key, value in row.items()} for row in rows)
    return buffer.getvalue().encode()


def machine() -> str:
    """The CPU model, logical CPUs and torch version, for the run-time note of a report."""
    model = platform.processor() or platform.machine()
    with contextlib.suppress(OSError, StopIteration):
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        model = next(line.split(":", 1)[1].strip() for line in lines if line.startswith("model name"))
    return f"{model}, {os.cpu_count()} logical CPUs, torch {torch.__version__}"
