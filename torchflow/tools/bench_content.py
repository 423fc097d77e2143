"""What the random preset's street content costs: ms a pair of the preset with each named `RandomRanges`
(`torchflow.scene.random_content`: "classic", today's draws; "full", every content draw on; "default",
`RandomRanges()`), and each one's ratio to the first named.

Every dataset serves the same shuffled indices, so pair i of each has the same camera, speed, vehicles
and sun (the content draws come from generators of their own) and differs only by its content; the
datasets are timed in turn pair by pair, on one torch thread, in this process, after one warm-up pair
each, so that a change in the machine's load hits all of them alike. `torchflow bench dataset --preset
random --ranges classic,full` runs it after its own figures.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Sequence

import torch

from torchflow.arguments import PAPER_SIZE

__all__ = ["content_cost"]


def content_cost(
    ranges: Sequence[str],
    supersample: int,
    pairs: int,
    size=PAPER_SIZE,
    device: str | None = None,
    threads: int = 1,
) -> dict:
    """Ms a pair of `SyntheticDrivingDataset(preset="random", ranges=named_ranges(name))` for each name of
    `ranges`, alternated over the same `pairs` shuffled indices on `threads` torch threads.

    Returns:
        {"ranges": names, "supersample", "size", "pairs", "threads", "ms": ms a pair of each,
        "ratio": ms / ms of the first, "faces": mean faces of each's scenes}; printed as lines, a table
        and a JSON line.
    """
    from torchflow.data.dataset import SyntheticDrivingDataset
    from torchflow.scene.random_content import named_ranges

    length = max(64, 4 * pairs)
    options = dict(preset="random", length=length, seed=0, supersample=supersample, size=tuple(size))
    datasets = [
        SyntheticDrivingDataset(ranges=named_ranges(name), device=device, **options) for name in ranges
    ]
    order = torch.randperm(length, generator=torch.Generator().manual_seed(2))[: pairs + 1].tolist()
    faces = [
        statistics.mean(int(d.pair_scene(i)[0].geometry.faces.shape[0]) for i in order[1:]) for d in datasets
    ]
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        for dataset in datasets:
            dataset[order[0]]
        spent = [0.0] * len(datasets)
        for index in order[1:]:
            for slot, dataset in enumerate(datasets):
                start = time.perf_counter()
                dataset[index]
                spent[slot] += time.perf_counter() - start
    finally:
        torch.set_num_threads(previous)
    ms = [1e3 * t / pairs for t in spent]
    result = {"ranges": list(ranges), "supersample": supersample, "size": list(size), "pairs": pairs,
              "threads": threads, "ms": ms, "ratio": [m / ms[0] for m in ms], "faces": faces}  # fmt: skip
    for name, m, ratio, f in zip(ranges, ms, result["ratio"], faces, strict=True):
        print(
            f"content preset=random ranges={name} k={supersample}: {m:.0f} ms a pair on {threads} torch "
            f"thread{'s' if threads > 1 else ''} ({pairs} pairs at {size[1]}x{size[0]}, alternated with "
            f"the other ranges), {ratio:.2f}x ranges={ranges[0]}; {f:.0f} faces a scene on average",
            flush=True,
        )
    print(f"| ranges | ms a pair (k={supersample}) | / {ranges[0]} | faces |")
    print("| --- | --- | --- | --- |")
    for name, m, ratio, f in zip(ranges, ms, result["ratio"], faces, strict=True):
        print(f"| {name} | {m:.0f} | {ratio:.2f} | {f:.0f} |")
    print(json.dumps({"bench": "content", "results": [result]}))
    return result
