"""`torchflow bench dataset`: SyntheticDrivingDataset through a DataLoader, against one thread alone.

The DataLoader figure is pairs per second seen by the training loop. Two more figures say where it
stands against the machine: the time a sample takes to render inside a worker (each worker's own thread
time), and the pairs per second of the same dataset rendered in this process on one thread, without a
DataLoader. Their ratio is what the workers actually gain; on a machine whose cores slow each other
down (shared caches, memory bandwidth, a host's scheduling of virtual CPUs) it is well below the
number of workers even when the DataLoader itself costs nothing.
"""

from __future__ import annotations

import json
import time

import torch

from torchflow.tools.bench import _peak_rss_mb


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
        sample["peak_rss_mb"] = _peak_rss_mb()
        return sample


def _one_thread(dataset, pairs: int, warmup: int) -> float:
    """Pairs per second of `dataset` rendered here on one torch thread, over shuffled indices."""
    order = torch.randperm(len(dataset), generator=torch.Generator().manual_seed(1)).tolist()
    order = (order * (1 + (warmup + pairs) // len(order)))[: warmup + pairs]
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


def bench_dataset(
    preset: str, supersample: int, batches: int, batch_size: int, workers: int, size=(480, 640)
) -> dict:
    """Pairs per second and peak resident memory per worker of SyntheticDrivingDataset in a DataLoader,
    for image1 + image2 + flow + valid at `size` (H, W); then the same dataset on one thread alone."""
    from torchflow.data.dataset import SyntheticDrivingDataset, worker_init

    kwargs = {"length": batches * batch_size * 4, "seed": 0} if preset == "random" else {}
    dataset = SyntheticDrivingDataset(preset=preset, supersample=supersample, size=tuple(size), **kwargs)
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
    del iterator, loader  # the workers stop before the one-thread run, so it has the machine to itself
    pairs = batches * batch_size
    alone = _one_thread(dataset, pairs, warmup=min(8, pairs))
    row = {
        "preset": preset,
        "supersample": supersample,
        "workers": workers,
        "batch_size": batch_size,
        "pairs": pairs,
        "pairs_per_second": pairs / seconds,
        "peak_rss_mb_per_worker": peak,
        "render_ms_in_worker": render_ms / pairs,
        "one_thread_pairs_per_second": alone,
        "one_thread_ms": 1e3 / alone,
        "size": list(size),
    }
    print(
        f"dataset preset={preset} k={supersample}: {row['pairs_per_second']:.2f} pairs/s through a "
        f"DataLoader with {workers} workers (batch {batch_size}, image1+image2+flow+valid at "
        f"{size[1]}x{size[0]}), "
        f"peak RSS {peak:.0f} MB per worker; a pair renders in {row['render_ms_in_worker']:.0f} ms inside "
        f"a worker; one thread alone, no DataLoader: {alone:.2f} pairs/s ({row['one_thread_ms']:.0f} ms a "
        f"pair), so the workers give {row['pairs_per_second'] / alone:.2f}x one thread",
        flush=True,
    )
    print(json.dumps({"bench": "dataset", "results": [row]}))
    return row
