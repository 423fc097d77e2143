"""What the benchmarks share: medians of timed runs (alone or interleaved), the process's peak resident
memory, and the share of pixels adaptive supersampling refines."""

from __future__ import annotations

import resource
import statistics
import time

import torch

__all__ = ["interleaved_medians_ms", "median_ms", "peak_rss_mb", "refined_share", "synchronize"]


def synchronize(device: str) -> None:
    """Wait for the work queued on `device` (CUDA), so that a timing covers it."""
    if str(device).startswith("cuda"):
        torch.cuda.synchronize()


def median_ms(fn, repeats: int, warmup: int = 10) -> float:
    """Median ms of `repeats` runs of `fn()` after `warmup` untimed runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def peak_rss_mb() -> float:
    """The peak resident memory of this process so far, MB (Linux's ru_maxrss is in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def interleaved_medians_ms(fns, repeats: int, warmup: int = 10) -> list[float]:
    """Median ms of each function, run in turn (one call of each per round), so that a slow spell of the
    machine slows them all alike."""
    for _ in range(warmup):
        for fn in fns:
            fn()
    times = [[] for _ in fns]
    for _ in range(repeats):
        for fn, held in zip(fns, times, strict=True):
            start = time.perf_counter()
            fn()
            held.append((time.perf_counter() - start) * 1e3)
    return [statistics.median(held) for held in times]


def refined_share(scene, frames, k: int, mode: str, device: str) -> float | None:
    """Mean share of the pixels that adaptive supersampling refines over `frames` (None for k = 1 or
    full supersampling)."""
    if k == 1 or mode != "adaptive":
        return None
    from torchflow.render.supersample import refined_pixels
    from torchflow.view import FrameView

    shares = [float(refined_pixels(FrameView.of(scene, f, device=device), k).float().mean()) for f in frames]
    return statistics.mean(shares)
