"""The rules every layer applies to its arguments, and the named defaults they share.

Each rule checks one kind of argument and returns it normalised, or raises a `UserError` whose message
names the argument (as the caller calls it: `name=`) and the value received. Library functions call these
rules with their own argument names; the command line maps its flags onto the same arguments and lets the
library say what is wrong, so one rule has one message wherever it is broken.

    >>> from torchflow.arguments import check_size, check_step
    >>> check_size((480, 640))
    (480, 640)
    >>> check_step(2, frames=10)
    2
"""

from __future__ import annotations

import difflib
import math
import os

import torch

from torchflow.errors import UserError

__all__ = [
    "DEFAULT_SUPERSAMPLE",
    "NEAR",
    "PAPER_SIZE",
    "SEED_LIMIT",
    "SUPERSAMPLES",
    "available_memory",
    "check_device",
    "check_fits",
    "check_frame",
    "check_memory_limit",
    "check_names",
    "check_seed",
    "check_size",
    "check_step",
    "check_supersample",
    "is_int",
]

PAPER_SIZE = (480, 640)
"""(H, W) of the paper's camera, 640×480: the default size of every sequence, sample and export."""
SUPERSAMPLES = (1, 2, 4)
"""The supersampling factors k of the images (k × k samples a pixel where they are taken)."""
DEFAULT_SUPERSAMPLE = 2
"""The default k: with the default blur it keeps the back-warp NRMSE of every paper pair below the
paper's (docs/images.md)."""
NEAR = 0.05
"""The near plane of every camera, in metres."""
SEED_LIMIT = 2**31
"""Seeds are ints in [0, SEED_LIMIT)."""


def is_int(value) -> bool:
    """True for an int that is not a bool (`True` is not a frame number)."""
    return isinstance(value, int) and not isinstance(value, bool)


def check_size(size, name: str = "size", *, minimum: int = 1, bytes_per_pixel: float | None = None,
               memory_limit: int | None = None) -> tuple[int, int]:  # fmt: skip
    """`size` as (H, W), two ints >= `minimum`.

    Args:
        size: (H, W) in pixels.
        name: the argument's name in the caller's messages.
        minimum: the smallest height and width the caller can use.
        bytes_per_pixel: the caller's working memory per pixel; with it a size whose working memory is
            more than `memory_limit` is refused at once (`check_fits`), before anything is allocated.
        memory_limit: bytes the caller may use (default: the memory available now, `available_memory`;
            `math.inf`: no ceiling).

    Returns:
        (H, W) as a tuple of ints.
    """
    try:
        height, width = size
    except (TypeError, ValueError):
        raise UserError(f"{name} must be (H, W) in pixels, got {size!r}") from None
    if not (is_int(height) and is_int(width) and height >= minimum and width >= minimum):
        raise UserError(f"{name} must be (H, W), two ints >= {minimum}, got {size!r}")
    if bytes_per_pixel is not None:
        check_fits(height * width * bytes_per_pixel, f"{name} {height}x{width} (H x W)", memory_limit)
    return int(height), int(width)


def available_memory() -> int:
    """Bytes of memory available to this process now: MemAvailable of /proc/meminfo where there is one,
    else the free physical pages."""
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 2**62  # no way to tell: refuse nothing


def check_fits(needed: float, what: str, memory_limit: int | None = None) -> None:
    """A `UserError` unless `needed` bytes of working memory for `what` fit in `memory_limit` bytes
    (default `available_memory()`); the message says how much is needed and how much there is."""
    limit = available_memory() if memory_limit is None else memory_limit
    if limit != math.inf and needed > limit:
        raise UserError(
            f"{what} needs about {needed / 2**30:.1f} GiB of working memory, but {limit / 2**30:.1f} GiB "
            "is available; choose a smaller size (or raise the memory limit if more will be free)"
        )


def check_memory_limit(memory_limit, name: str = "memory_limit") -> int | float | None:
    """`memory_limit` as None (the memory available when checked), a positive int of bytes, or
    `math.inf` (no ceiling), the forms `check_size` and `check_fits` take."""
    if memory_limit is None or memory_limit == math.inf or (is_int(memory_limit) and memory_limit >= 1):
        return memory_limit
    raise UserError(f"{name} must be None, a positive int of bytes or math.inf, got {memory_limit!r}")


def check_step(step, name: str = "step", *, frames: int | None = None, span: int = 2,
               where: str = "") -> int:  # fmt: skip
    """`step` as an int >= 1 such that a sample of `span` frames, `step` apart, fits in `frames` frames.

    Args:
        step: frames between the two frames of a pair (between consecutive frames of a clip).
        name: the argument's name in the caller's messages.
        frames: frames of the shortest sequence the step applies to (None: no limit).
        span: frames of one sample (2 for a pair, N for a clip of N frames).
        where: which sequences `frames` is of, for the message (e.g. "of scene 'S1T1'").
    """
    if not is_int(step) or step < 1:
        raise UserError(f"{name} must be an int >= 1 (a pair is frames t, t + {name}), got {step!r}")
    if frames is not None and (span - 1) * step > frames - 1:
        if frames < span:
            raise UserError(
                f"a sample of {span} frames needs at least {span} frames, but there are {frames}"
                f"{' ' + where if where else ''}: no {name} fits"
            )
        largest = (frames - 1) // (span - 1)
        raise UserError(
            f"{name} {step} passes the last frame ({frames} frames{' ' + where if where else ''}, a sample "
            f"spans {(span - 1) * step + 1}); choose {name} <= {largest}"
        )
    return step


def check_frame(frame, name: str = "frame", *, last: int, what: str = "") -> int:
    """`frame` as an int in [0, last]; `what` says what bounds it, for the message."""
    if not is_int(frame) or not 0 <= frame <= last:
        bound = f" ({what})" if what else ""
        raise UserError(f"{name} must be an int in [0, {last}]{bound}, got {frame!r}")
    return frame


def check_seed(seed, name: str = "seed") -> int:
    """`seed` as an int in [0, 2**31)."""
    if not is_int(seed) or not 0 <= seed < SEED_LIMIT:
        raise UserError(f"{name} must be an int in [0, 2**31), got {seed!r}")
    return seed


def check_supersample(supersample, name: str = "supersample") -> int:
    """`supersample` as one of `SUPERSAMPLES`."""
    if not is_int(supersample) or supersample not in SUPERSAMPLES:
        raise UserError(f"{name} must be one of {', '.join(map(str, SUPERSAMPLES))}, got {supersample!r}")
    return supersample


def check_device(device, name: str = "device") -> torch.device:
    """`device` (None for the CPU, a string or a torch.device) as a torch.device that exists here."""
    try:
        resolved = torch.device("cpu" if device is None else device)
    except (RuntimeError, TypeError) as error:
        raise UserError(f"{name} must be None, 'cpu', 'cuda' or a torch.device, got {device!r}") from error
    if resolved.type == "cuda" and not torch.cuda.is_available():
        raise UserError(f"{name} {device!r} asks for CUDA, but no CUDA device is available here")
    return resolved


def check_names(names, name: str, choices) -> tuple[str, ...]:
    """`names`, a non-empty sequence of strings each in `choices`, deduplicated in order.

    An empty sequence is an error (it would silently mean "nothing" or, to a caller filling in defaults,
    "everything"); a lone string is an error too (it would be read letter by letter).
    """
    if isinstance(names, str):
        raise UserError(f"{name} must be a sequence of names, got the string {names!r}")
    try:
        names = tuple(names)
    except TypeError:
        raise UserError(f"{name} must be a sequence of names, got {names!r}") from None
    if not names:
        raise UserError(f"{name} is empty; choose at least one of {', '.join(map(str, choices))}")
    unknown = [n for n in names if n not in choices]
    if unknown:
        near = difflib.get_close_matches(str(unknown[0]), [str(c) for c in choices], n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise UserError(
            f"{name} has unknown names {unknown}{hint}; choose from {', '.join(map(str, choices))}"
        )
    return tuple(dict.fromkeys(names))
