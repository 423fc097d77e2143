"""`torchflow bench dataset`: SyntheticDrivingDataset through a DataLoader, against one thread alone.

The DataLoader figure is pairs per second seen by the training loop. Two more figures say where it
stands against the machine: the time a sample takes to render inside a worker (each worker's own thread
time), and the pairs per second of the same dataset rendered in this process on one thread, without a
DataLoader. Their ratio is what the workers actually gain; on a machine whose cores slow each other
down (shared caches, memory bandwidth, a host's scheduling of virtual CPUs) it is well below the
number of workers even when the DataLoader itself costs nothing.

The same run then measures the other modes through the same DataLoader settings: supersample 1, full
supersample 2 (every pixel k × k, where the default supersamples adaptively, only the pixels whose
footprint holds a change of surface), and clips (`SyntheticDrivingDataset(clip=N)`, each frame rendered
once), whose pairs per second are clips per second × (N − 1); the share of pixels the default's
adaptive supersampling refines, over the first frames of the pairs timed alone; and what a pair at the
default supersampling costs against one at supersample 1, on 1 and on 2 torch threads in this process,
the two kinds alternated pair by pair so that a change in the machine's load hits both alike.

`bench_datasets` runs all of it for several presets in one run and ends with a table of them.
"""

from __future__ import annotations

import json
import statistics
import time

import torch

from torchflow.arguments import PAPER_SIZE
from torchflow.render.image import DEFAULT_SUPERSAMPLE_MODE
from torchflow.tools.bench_timing import peak_rss_mb, refined_share

__all__ = ["CLIP", "PRESETS", "RATIO_THREADS", "bench_dataset", "bench_datasets", "supersample_cost"]

CLIP = 5  # frames of a sample in the clip mode (video flow methods train on 3-5)
PRESETS = ("paper", "random")  # the dataset's presets
RATIO_THREADS = (1, 2)  # torch threads at which a default pair is timed against a supersample-1 pair


class _Measured(torch.utils.data.Dataset):
    """Wraps a dataset so every sample also reports its process's peak RSS (MB) and the thread time (ms)
    its rendering took."""

    def __init__(self, dataset):
        self.dataset = dataset

    def __len__(self):
        return len(self.dataset)

    def __getitem__(self, index):
        start = time.thread_time()
        sample = self.dataset[index]
        sample["render_ms"] = (time.thread_time() - start) * 1e3
        sample["peak_rss_mb"] = peak_rss_mb()
        return sample


def _shuffled(dataset, count: int) -> list[int]:
    """`count` indices of `dataset` in a fixed shuffled order (repeated when the dataset is shorter)."""
    order = torch.randperm(len(dataset), generator=torch.Generator().manual_seed(1)).tolist()
    return (order * (1 + count // len(order)))[:count]


def _one_thread(dataset, pairs: int, warmup: int) -> float:
    """Pairs per second of `dataset` rendered here on one torch thread, over shuffled indices."""
    order = _shuffled(dataset, warmup + pairs)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for index in order[:warmup]:
            dataset[index]
        start = time.perf_counter()
        for index in order[warmup:]:
            dataset[index]
        return pairs / (time.perf_counter() - start)
    finally:
        torch.set_num_threads(threads)


def _through_loader(dataset, batches: int, batch_size: int, workers: int) -> dict:
    """Samples per second of `dataset` through a DataLoader over shuffled indices, after a warm-up batch
    from every worker, with the thread time a sample takes inside a worker and the workers' peak RSS."""
    from torchflow.data.dataset import worker_init

    loader = torch.utils.data.DataLoader(
        _Measured(dataset),
        batch_size=batch_size,
        shuffle=True,
        generator=torch.Generator().manual_seed(0),
        num_workers=workers,
        worker_init_fn=worker_init if workers else None,
        persistent_workers=workers > 0,
    )
    iterator = iter(loader)
    for _ in range(max(1, workers)):  # warm-up: a batch from every worker (start, textures, first scenes)
        next(iterator)
    start = time.perf_counter()
    peak = render_ms = 0.0
    for _ in range(batches):
        batch = next(iterator)
        peak = max(peak, float(batch["peak_rss_mb"].max()))
        render_ms += float(batch["render_ms"].sum())
    seconds = time.perf_counter() - start
    del iterator, loader  # the workers stop here, so the next measurement has the machine to itself
    samples = batches * batch_size
    return {"samples": samples, "seconds": seconds, "peak_rss_mb": peak, "render_ms": render_ms / samples}


def bench_dataset(
    preset: str,
    supersample: int,
    batches: int,
    batch_size: int,
    workers: int,
    size=PAPER_SIZE,
    clip: int = CLIP,
    device: str | None = None,
    ranges: str | None = None,
) -> dict:
    """Pairs per second and peak resident memory per worker of SyntheticDrivingDataset in a DataLoader,
    for image1 + image2 + flow + valid at `size` (H, W), and the same dataset on one thread alone (run
    first); then, in the same run, the other modes through the DataLoader: supersample 1, full
    supersample 2, and clips of `clip` frames at `supersample` (their pairs per second: clips per
    second × (clip − 1)).

    Returns the row of the first figures, with "modes": one dict per mode (the first is the default's):
    mode, supersample, supersample_mode ("adaptive" or "full"; the same at k = 1), clip (None for
    pairs), samples, pairs, pairs_per_second, samples_per_second, render_ms_in_worker (a sample's),
    peak_rss_mb_per_worker; and "refined_share", the mean share of pixels the default refines (None
    when it refines none: k = 1). `ranges` names the random preset's `RandomRanges`
    (`torchflow.scene.random_content.named_ranges`; None: the dataset's default), shown after the preset
    ("random/full") and kept in the row's "ranges".
    """
    from torchflow.data.dataset import SyntheticDrivingDataset
    from torchflow.scene.random_content import named_ranges

    if device is not None and str(device).startswith("cuda"):
        workers = 0

    def dataset(k: int, frames: int | None = None, mode: str = DEFAULT_SUPERSAMPLE_MODE):
        kwargs = {"length": batches * batch_size * 4, "seed": 0} if preset == "random" else {}
        if ranges is not None:
            kwargs["ranges"] = named_ranges(ranges)
        return SyntheticDrivingDataset(preset=preset, supersample=k, size=tuple(size), clip=frames,
                                       supersample_mode=mode, device=device, **kwargs)  # fmt: skip

    default = dataset(supersample)
    pairs = batches * batch_size
    # First, with no worker running: it also builds the textures and streets that every loader's
    # workers then inherit, so no mode pays for them inside its timing and the order of modes is fair.
    alone = _one_thread(default, pairs, warmup=min(8, pairs))
    measured = _through_loader(default, batches, batch_size, workers)
    seconds, peak = measured["seconds"], measured["peak_rss_mb"]
    label = preset if ranges is None else f"{preset}/{ranges}"
    row = {
        "preset": label,
        "ranges": ranges,
        "supersample": supersample,
        "workers": workers,
        "batch_size": batch_size,
        "pairs": pairs,
        "pairs_per_second": pairs / seconds,
        "peak_rss_mb_per_worker": peak,
        "render_ms_in_worker": measured["render_ms"],
        "one_thread_pairs_per_second": alone,
        "one_thread_ms": 1e3 / alone,
        "size": list(size),
    }
    print(
        f"dataset preset={label} k={supersample}: {row['pairs_per_second']:.2f} pairs/s through a "
        f"DataLoader with {workers} workers (batch {batch_size}, image1+image2+flow+valid at "
        f"{size[1]}x{size[0]}), "
        f"peak RSS {peak:.0f} MB per worker; a pair renders in {row['render_ms_in_worker']:.0f} ms inside "
        f"a worker; one thread alone, no DataLoader: {alone:.2f} pairs/s ({row['one_thread_ms']:.0f} ms a "
        f"pair), so the workers give {row['pairs_per_second'] / alone:.2f}x one thread",
        flush=True,
    )
    modes = [_mode_row("default", supersample, DEFAULT_SUPERSAMPLE_MODE, None, measured)]
    others = (
        ("k=1", 1, DEFAULT_SUPERSAMPLE_MODE, None),
        ("full k=2", 2, "full", None),
        (f"clip {clip}", supersample, DEFAULT_SUPERSAMPLE_MODE, clip),
    )
    for name, k, image_mode, frames in others:
        measured = _through_loader(dataset(k, frames, image_mode), batches, batch_size, workers)
        mode = _mode_row(name, k, image_mode, frames, measured)
        modes.append(mode)
        clips = "" if frames is None else f" ({mode['samples_per_second']:.2f} clips/s of {frames} frames)"
        print(
            f"dataset preset={label} {name}: {mode['pairs_per_second']:.2f} pairs/s{clips} through the "
            f"same DataLoader, {mode['pairs_per_second'] / row['pairs_per_second']:.2f}x the default's; "
            f"a {'pair' if frames is None else 'clip'} renders in {mode['render_ms_in_worker']:.0f} ms "
            f"inside a worker, peak RSS {mode['peak_rss_mb_per_worker']:.0f} MB per worker",
            flush=True,
        )
    row["modes"] = modes
    row["refined_share"] = _refined(default, pairs, supersample, device or "cpu")
    if row["refined_share"] is not None:
        print(
            f"dataset preset={label} k={supersample} ({DEFAULT_SUPERSAMPLE_MODE}): "
            f"{100 * row['refined_share']:.2f} % of the pixels refined (mean over the first frames of "
            f"{pairs} shuffled pairs)",
            flush=True,
        )
    row["supersample_cost"] = []
    if supersample != 1:
        for threads in RATIO_THREADS:
            cost = supersample_cost(default, dataset(1), pairs, threads)
            row["supersample_cost"].append(cost)
            print(
                f"dataset preset={label}: a k={supersample} pair costs {cost['ratio']:.2f}x a k=1 pair on "
                f"{threads} torch thread{'s' if threads > 1 else ''} ({cost['ms']:.0f} ms against "
                f"{cost['ms_k1']:.0f} ms, {pairs} pairs each, alternated)",
                flush=True,
            )
    print(json.dumps({"bench": "dataset", "results": [row]}))
    return row


def supersample_cost(default, k1, pairs: int, threads: int) -> dict:
    """Ms a pair of `default` and of `k1` (the same dataset at supersample 1) in this process on `threads`
    torch threads, alternated pair by pair over the same shuffled indices after one warm-up pair each.

    Returns {"threads", "ms", "ms_k1", "ratio"} (ratio = ms / ms_k1).
    """
    order = _shuffled(default, pairs + 1)
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        default[order[0]], k1[order[0]]
        spent = [0.0, 0.0]
        for index in order[1:]:
            for slot, dataset in enumerate((default, k1)):
                start = time.perf_counter()
                dataset[index]
                spent[slot] += time.perf_counter() - start
    finally:
        torch.set_num_threads(previous)
    ms, ms_k1 = (1e3 * t / pairs for t in spent)
    return {"threads": threads, "ms": ms, "ms_k1": ms_k1, "ratio": ms / ms_k1}


def bench_datasets(presets: list[str], supersample: int, batches: int, batch_size: int, workers: int,
                   size=PAPER_SIZE, clip: int = CLIP, device: str | None = None,
                   ranges: list[str] | None = None) -> list[dict]:  # fmt: skip
    """`bench_dataset` for every preset of `presets` in turn, then one table of their pairs per second
    (default, k = 1, clips) and default-against-k = 1 costs, and one JSON line of all rows.

    `ranges` (names of `torchflow.scene.random_content.RANGES`) measures the random preset once for each
    of them; with two or more, `torchflow.tools.bench_content.content_cost` then times a pair of each
    against the first, alternated, and prints ms a pair and their ratios."""
    from torchflow.tools.bench_content import content_cost

    jobs = [(p, r) for p in presets for r in (ranges if p == "random" and ranges else [None])]
    rows = [bench_dataset(preset, supersample, batches, batch_size, workers, size=size, clip=clip,
                          device=device, ranges=named) for preset, named in jobs]  # fmt: skip
    print(f"| preset | default (k={supersample}) pairs/s | k=1 pairs/s | clips of {clip}, pairs/s | "
          + " | ".join(f"k={supersample} / k=1, {t} thread{'s' if t > 1 else ''}" for t in RATIO_THREADS)
          + " |")  # fmt: skip
    print("| --- " * (4 + len(RATIO_THREADS)) + "|")
    for row in rows:
        by_mode = {mode["mode"]: mode["pairs_per_second"] for mode in row["modes"]}
        costs = [f"{cost['ratio']:.2f}" for cost in row["supersample_cost"]] or ["-"] * len(RATIO_THREADS)
        print(f"| {row['preset']} | {row['pairs_per_second']:.2f} | {by_mode['k=1']:.2f} | "
              f"{by_mode[f'clip {clip}']:.2f} | " + " | ".join(costs) + " |")  # fmt: skip
    print(json.dumps({"bench": "datasets", "results": rows}))
    if "random" in presets and ranges and len(ranges) > 1:
        content_cost(ranges, supersample, batches * batch_size, size=size, device=device)
    return rows


def _refined(dataset, pairs: int, supersample: int, device: str | None) -> float | None:
    """Mean share of the pixels the dataset's images refine, over the first frames of `pairs` shuffled
    samples (None where they refine none)."""
    if supersample == 1 or DEFAULT_SUPERSAMPLE_MODE != "adaptive":
        return None
    shares = []
    for index in _shuffled(dataset, pairs):
        scene, frame, _ = dataset.pair_scene(index)
        shares.append(refined_share(scene, (frame,), supersample, DEFAULT_SUPERSAMPLE_MODE, device))
    return statistics.mean(shares)


def _mode_row(name: str, supersample: int, image_mode: str, clip: int | None, measured: dict) -> dict:
    pairs = measured["samples"] * (1 if clip is None else clip - 1)
    return {
        "mode": name,
        "supersample": supersample,
        "supersample_mode": image_mode,
        "clip": clip,
        "samples": measured["samples"],
        "pairs": pairs,
        "pairs_per_second": pairs / measured["seconds"],
        "samples_per_second": measured["samples"] / measured["seconds"],
        "render_ms_in_worker": measured["render_ms"],
        "peak_rss_mb_per_worker": measured["peak_rss_mb"],
    }
