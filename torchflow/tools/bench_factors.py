"""`torchflow bench factors`: the time of a pair with an image-formation factor on, beside the plain pair.

For each paper sequence the first pair (flow, mask, valid and both images, `render_pair`'s defaults
otherwise) is rendered plain and with each chosen factor at its default strength (`FACTORS`), one run
of each in turn per round, so that both share the machine's state; the median over the rounds is
reported with the ratio to the plain pair. Motion blur also reports the sub-frame count N of each image
(`torchflow.render.motion_blur.blur_samples`) and the largest image-space path D over the shutter that
chose it: its images cost about N times the plain ones, the ground truth the same.
"""

from __future__ import annotations

import statistics
import time

import torch

from torchflow.render.motion_blur import DEFAULT_SHUTTER, blur_samples, shutter_displacement
from torchflow.scene.factors import MotionBlur
from torchflow.scene.presets import paper_sequence
from torchflow.truth import render_pair
from torchflow.view import FrameView

CASES = ("S1T1", "S4T4", "complex-S4T4")
OUTPUTS = ("flow", "mask", "valid", "image1", "image2")
FACTORS = {"blur": {"motion_blur": MotionBlur(shutter=DEFAULT_SHUTTER)}}
"""Factor name -> the `Scene.with_factors` changes of its default strength."""


def bench_factors(
    cases, factors, repeats: int, device: str, size: tuple[int, int] = (480, 640), supersample: int = 2
) -> list[dict]:
    """ms per pair plain and with each factor of `factors` (names of `FACTORS`) on each paper sequence
    of `cases` at `size` (H, W); one row a sequence and factor."""
    rows = []
    for name in cases:
        plain = paper_sequence(name, width=size[1], height=size[0])
        scenes = {"plain": plain, **{f: plain.with_factors(**FACTORS[f]) for f in factors}}

        def pair(scene):
            return render_pair(scene, 0, outputs=OUTPUTS, supersample=supersample, device=device)

        for scene in scenes.values():
            pair(scene)  # warm-up: textures, atlases and caches
        times = {key: [] for key in scenes}
        for _ in range(repeats):
            for key, scene in scenes.items():
                start = time.perf_counter()
                pair(scene)
                times[key].append((time.perf_counter() - start) * 1e3)
        plain_ms = statistics.median(times["plain"])
        for factor in factors:
            row = {
                "sequence": name,
                "size": list(size),
                "factor": factor,
                "supersample": supersample,
                "plain_ms": plain_ms,
                "factor_ms": statistics.median(times[factor]),
                "threads": torch.get_num_threads(),
            }
            row["ratio"] = row["factor_ms"] / plain_ms
            detail = ""
            if factor == "blur":
                blur = scenes[factor].factors.motion_blur
                views = [FrameView.of(scenes[factor], frame, device=device) for frame in (0, 1)]
                row["shutter"] = blur.shutter
                row["samples"] = [blur_samples(view) for view in views]
                row["displacement_px"] = [shutter_displacement(view, blur.shutter) for view in views]
                detail = (
                    f", shutter {blur.shutter:g}: {row['samples'][0]} and {row['samples'][1]} samples "
                    f"(paths up to {max(row['displacement_px']):.1f} px)"
                )
            rows.append(row)
            print(
                f"factors {name:>13} {size[1]}x{size[0]} {factor}: {row['factor_ms']:.0f} ms per pair "
                f"against {plain_ms:.0f} plain ({row['ratio']:.2f}x; flow + mask + two images, "
                f"k={supersample}, {row['threads']} threads){detail}",
                flush=True,
            )
    return rows
