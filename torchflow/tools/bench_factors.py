"""`torchflow bench factors`: the time of a pair with an image-formation factor on, beside the plain pair.

For each paper sequence the first pair (flow, mask, valid and both images, `render_pair`'s defaults
otherwise) is rendered plain and with each chosen factor at its default strength (`FACTORS`), one run
of each in turn per round, so that both share the machine's state; the median over the rounds is
reported with the ratio to the plain pair. Motion blur also reports the sub-frame count N of each image
(`torchflow.render.motion_blur.blur_samples`) and the largest image-space path D over the shutter that
chose it: its images cost about N times the plain ones, the ground truth the same. Fog, light and the
sensor act once on each rendered image (`torchflow.render.formation`): for them the time of that step
alone on frame 0's image is reported too (median of 10), as the pair's difference is within the run-to-run
variation of a pair; "light" is an evening sun (`Lighting.at(19.0)`, 8° up) with an exposure change of
half a stop a frame. "specular" is `DEFAULT_MATERIALS` (car paint and glass k_s 0.5, s 64, a half-wet
road) and "shadows" the sun's shadow map at its default resolution, whose raster alone on frame 0 is
reported too (median of 5).
"""

from __future__ import annotations

import dataclasses
import statistics
import time

import torch

from torchflow.arguments import DEFAULT_SUPERSAMPLE, PAPER_SIZE
from torchflow.render.formation import factor_images
from torchflow.render.motion_blur import DEFAULT_SHUTTER, blur_samples, shutter_displacement
from torchflow.render.shadows import sun_shadow_map
from torchflow.render.specular import DEFAULT_MATERIALS
from torchflow.scene.factors import Fog, LightChange, MotionBlur, Sensor, Shadows
from torchflow.scene.lighting import Lighting
from torchflow.scene.presets import paper_sequence
from torchflow.truth import render_pair
from torchflow.view import FrameView

__all__ = ["CASES", "FACTORS", "OUTPUTS", "bench_factors", "with_factor"]

CASES = ("S1T1", "S4T4", "complex-S4T4")
OUTPUTS = ("flow", "mask", "valid", "image1", "image2")
FACTORS = {
    "blur": {"motion_blur": MotionBlur(shutter=DEFAULT_SHUTTER)},
    "fog": {"fog": Fog(density=0.02)},
    "light": {"light_change": LightChange(exposure_per_frame=0.5), "lighting": Lighting.at(19.0)},
    "sensor": {"sensor": Sensor(shot=1e-3, read=5e-3, vignetting=0.5, gamma=2.2)},
    "specular": {"materials": DEFAULT_MATERIALS},
    "shadows": {"shadows": Shadows(enabled=True)},
}
"""Factor name -> the `Scene.with_factors` changes of its default strength ("lighting": the scene's)."""


def with_factor(scene, changes: dict):
    """`scene` with the changes of one `FACTORS` entry."""
    changes = dict(changes)
    lighting = changes.pop("lighting", None)
    scene = scene.with_factors(**changes)
    return scene if lighting is None else dataclasses.replace(scene, lighting=lighting)


def bench_factors(
    cases,
    factors,
    repeats: int,
    device: str,
    size: tuple[int, int] = PAPER_SIZE,
    supersample: int = DEFAULT_SUPERSAMPLE,
) -> list[dict]:
    """ms per pair plain and with each factor of `factors` (names of `FACTORS`) on each paper sequence
    of `cases` at `size` (H, W); one row a sequence and factor."""
    rows = []
    for name in cases:
        plain = paper_sequence(name, size=size)
        scenes = {"plain": plain, **{f: with_factor(plain, FACTORS[f]) for f in factors}}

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
            elif factor in ("specular", "shadows"):  # they act inside the shading of every sample
                if factor == "shadows":
                    view = FrameView.of(scenes[factor], 0, device=device)
                    view.fragments()
                    step = []
                    for _ in range(5):
                        start = time.perf_counter()
                        shadow_map = sun_shadow_map(view)
                        step.append((time.perf_counter() - start) * 1e3)
                    row["shadow_map_ms"] = statistics.median(step)
                    row["shadow_map_size"] = list(shadow_map.depth.shape)
                    detail = (
                        f", the sun's map {row['shadow_map_size'][1]}x{row['shadow_map_size'][0]} "
                        f"({shadow_map.texel:g} m texels) {row['shadow_map_ms']:.0f} ms a frame"
                    )
            else:
                scene = scenes[factor]
                view = FrameView.of(scene, 0, device=device)
                image = pair(scene)["image1"]
                step = []
                for _ in range(10):
                    start = time.perf_counter()
                    factor_images(image, view)
                    step.append((time.perf_counter() - start) * 1e3)
                row["factor_step_ms"] = statistics.median(step)
                detail = f", the factor's own step {row['factor_step_ms']:.1f} ms a frame"
            rows.append(row)
            print(
                f"factors {name:>13} {size[1]}x{size[0]} {factor}: {row['factor_ms']:.0f} ms per pair "
                f"against {plain_ms:.0f} plain ({row['ratio']:.2f}x; flow + mask + two images, "
                f"k={supersample}, {row['threads']} threads){detail}",
                flush=True,
            )
    return rows
