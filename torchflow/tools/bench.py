"""The benchmarks behind `torchflow bench flow`, `silhouettes` and `images` (`raster` is in
bench_raster.py, `dataset` in bench_loader.py, `export` in bench_export.py, `factors` in bench_factors.py,
`accuracy` in accuracy.py); each takes the (H, W) size to render at and checks it (`check_size`).
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time

import torch

from torchflow.arguments import PAPER_SIZE, check_size, check_supersample
from torchflow.errors import UserError
from torchflow.scene import presets
from torchflow.tools.bench_timing import (
    interleaved_medians_ms,
    median_ms,
    peak_rss_mb,
    refined_share,
    synchronize,
)

__all__ = [
    "FLOW_CASES",
    "IMAGE_CASES",
    "IMAGE_OUTPUTS",
    "STEREO_PAIR_OUTPUTS",
    "bench_flow",
    "bench_images",
    "bench_images_all_pairs",
    "bench_silhouettes",
    "flow_case",
    "silhouettes_case",
]

FLOW_CASES = ("S1T1", "complex-S4T4")
STEREO_PAIR_OUTPUTS = ("flow", "mask", "valid", "scene_flow", "disparity", "disparity_next", "disparity_mask",
                       "disparity_valid")  # fmt: skip


def flow_case(
    name: str,
    repeats: int,
    device: str,
    size: tuple[int, int] = PAPER_SIZE,
    baseline: float = presets.KITTI_BASELINE,
) -> dict:
    """Time `render_pair` (flow + mask) and its two rasters for the first pair of a paper sequence at
    `size` (H, W), and the stereo pair: the same with scene flow, disparity at t and t + 1 and the right
    view's mask (`STEREO_PAIR_OUTPUTS`), which adds the right camera's raster of frame t, on a rig of
    `baseline` metres. The three are timed in turn, one run of each per round."""
    from torchflow.scene.presets import paper_sequence
    from torchflow.truth import render_pair
    from torchflow.view import FrameView

    size = check_size(size)
    if isinstance(baseline, bool) or not isinstance(baseline, int | float) or not 0 < baseline < math.inf:
        raise UserError(f"baseline must be a positive number of metres, got {baseline!r}")
    scene = paper_sequence(name, size=(size[0], size[1]))
    stereo_scene = scene.with_baseline(baseline)
    faces = scene.geometry.faces

    def pair():
        out = render_pair(scene, 0, outputs=("flow", "mask", "valid"), device=device)
        synchronize(device)
        return out

    def stereo_pair():
        out = render_pair(stereo_scene, 0, outputs=STEREO_PAIR_OUTPUTS, device=device)
        synchronize(device)
        return out

    def rasters():  # the two frame views render_pair makes, each rasterised once
        for frame in (0, 1):
            FrameView.of(scene, frame, device=device).fragments()
        synchronize(device)

    out = pair()
    magnitude = out["flow"].norm(dim=0)[out["valid"]]
    stereo_out = stereo_pair()
    pair_ms, stereo_ms, rasters_ms = interleaved_medians_ms((pair, stereo_pair, rasters), repeats)
    return {
        "sequence": name,
        "triangles": int(faces.shape[0]),
        "size": list(size),
        "device": device,
        "threads": torch.get_num_threads(),
        "render_pair_ms": pair_ms,
        "stereo_pair_ms": stereo_ms,
        "baseline_m": baseline,
        "two_rasters_ms": rasters_ms,
        "valid_fraction": float(out["valid"].float().mean()),
        "disparity_valid_fraction": float(stereo_out["disparity_valid"].float().mean()),
        "max_displacement_px": float(magnitude.max()),
        "peak_rss_mb": peak_rss_mb(),
    }


def bench_flow(
    cases: list[str],
    repeats: int,
    device: str,
    size: tuple[int, int] = PAPER_SIZE,
    baseline: float = presets.KITTI_BASELINE,
) -> list[dict]:
    """Time render_pair, mono and stereo, for each case at `size` (H, W) and print a line each plus one
    JSON line."""
    size = check_size(size)
    results = []
    for name in cases:
        row = flow_case(name, repeats, device, size, baseline)
        results.append(row)
        print(
            f"flow {name:>13} ({row['triangles']} triangles, {size[1]}x{size[0]}, {device}, "
            f"{row['threads']} threads): "
            f"render_pair {row['render_pair_ms']:6.1f} ms per pair (of which two rasters "
            f"{row['two_rasters_ms']:.1f} ms), stereo pair {row['stereo_pair_ms']:6.1f} ms (+ scene flow, "
            f"disparities, right view at {baseline} m), max displacement {row['max_displacement_px']:.2f} px",
            flush=True,
        )
    print(json.dumps({"bench": "flow", "results": results}))
    return results


def silhouettes_case(name: str, repeats: int, device: str, size: tuple[int, int] = PAPER_SIZE) -> dict:
    """Time `raster.antialias` on frame 0 of a paper sequence at `size` (H, W): the pass alone, and
    rasterize + interpolated colours + antialias forward and backward (the cost of an image with silhouette
    gradients)."""
    from torchflow.raster import antialias, edge_topology, interpolate, rasterize
    from torchflow.scene.presets import paper_sequence
    from torchflow.view import FrameView

    size = check_size(size)
    scene = paper_sequence(name, size=(size[0], size[1]))
    view = FrameView.of(scene, 0, device=device)
    faces, base, vert_slot = view.faces, view.verts, view.geometry.vert_slot.to(device)
    colours = torch.rand(base.shape[0], 3, device=device, generator=torch.Generator(device).manual_seed(0))
    topology_ms = median_ms(lambda: edge_topology(faces, base, vert_slot), repeats, 2)
    topology = edge_topology(faces, base, vert_slot)
    fragments = rasterize(base, faces, scene.intrinsics)
    colour = interpolate(colours, fragments, faces)

    def blend():
        antialias(colour, fragments, base, faces, scene.intrinsics, topology=topology)
        synchronize(device)

    def forward(verts):
        frags = rasterize(verts, faces, scene.intrinsics)
        return antialias(interpolate(colours, frags, faces), frags, verts, faces, scene.intrinsics,
                         topology=topology)  # fmt: skip

    def plain():
        verts = base.clone().requires_grad_(True)
        frags = rasterize(verts, faces, scene.intrinsics)
        interpolate(colours, frags, faces).sum().backward()
        synchronize(device)

    def with_silhouettes():
        verts = base.clone().requires_grad_(True)
        forward(verts).sum().backward()
        synchronize(device)

    changed = int((forward(base) != colour).any(-1).sum())
    return {
        "sequence": name,
        "triangles": int(faces.shape[0]),
        "size": list(size),
        "device": device,
        "threads": torch.get_num_threads(),
        "topology_ms": topology_ms,
        "antialias_ms": median_ms(blend, repeats),
        "backward_plain_ms": median_ms(plain, repeats),
        "backward_silhouettes_ms": median_ms(with_silhouettes, repeats),
        "blended_pixels": changed,
    }


def bench_silhouettes(
    cases: list[str], repeats: int, device: str, size: tuple[int, int] = PAPER_SIZE
) -> list[dict]:
    """Time the silhouette pass for each case at `size` (H, W); a line each plus one JSON line."""
    size = check_size(size)
    results = []
    for name in cases:
        row = silhouettes_case(name, repeats, device, size)
        results.append(row)
        print(
            f"silhouettes {name:>13} ({row['triangles']} triangles, {size[1]}x{size[0]}, {device}, "
            f"{row['threads']} threads): antialias {row['antialias_ms']:.1f} ms ({row['blended_pixels']} "
            f"pixels blended), edge_topology {row['topology_ms']:.1f} ms once; rasterize + interpolate "
            "forward and backward "
            f"{row['backward_plain_ms']:.1f} ms, with antialias {row['backward_silhouettes_ms']:.1f} ms",
            flush=True,
        )
    print(json.dumps({"bench": "silhouettes", "results": results}))
    return results


IMAGE_CASES = ("S1T1", "S4T4", "complex-S1T1", "complex-S4T4")
IMAGE_OUTPUTS = ("flow", "mask", "valid", "image1", "image2")


def _image_settings(supersamples, modes) -> list[tuple[int, str]]:
    """(k, mode) of each row: k = 1 once (both modes are the same there), every mode for k > 1."""
    for i, k in enumerate(supersamples):
        check_supersample(k, f"supersamples[{i}]")
    return [(k, mode) for k in supersamples for mode in (modes if k > 1 else modes[:1])]


def _check_sigma(sigma, name: str) -> float:
    if isinstance(sigma, bool) or not isinstance(sigma, int | float) or not 0 <= sigma < math.inf:
        raise UserError(f"{name} must be a number of pixels >= 0 (0: no filter), got {sigma!r}")
    return float(sigma)


def bench_images(
    cases,
    supersamples,
    filter_sigmas,
    repeats: int,
    device: str,
    size: tuple[int, int] = PAPER_SIZE,
    modes=("adaptive", "full"),
) -> list[dict]:
    """NRMSE of the back-warped first pair, ms per pair (flow, mask and both images) and the share of
    pixels refined for each supersampling factor k, mode (k > 1: "adaptive", "full") and sigma of the
    Gaussian anti-aliasing filter (`filter_sigmas`, pixels), at
    `size` (H, W). The settings of one sequence are timed in turn within every repeat, so that they
    share the machine's state; the median over the repeats is reported, with its ratio to k = 1 (the
    first setting) when there is one."""
    from torchflow.evaluation.validate import backward_warp, nrmse
    from torchflow.scene.presets import paper_sequence
    from torchflow.truth import render_pair

    size = check_size(size)
    sigmas = [_check_sigma(sigma, f"filter_sigmas[{i}]") for i, sigma in enumerate(filter_sigmas)]
    settings = [(k, mode, sigma) for k, mode in _image_settings(supersamples, modes) for sigma in sigmas]
    results = []
    for name in cases:
        scene = paper_sequence(name, size=size)

        def pair(k, mode, sigma, scene=scene):
            return render_pair(scene, 0, outputs=IMAGE_OUTPUTS, supersample=k, supersample_mode=mode,
                               filter_sigma=sigma, device=device)  # fmt: skip

        rows = []
        for k, mode, sigma in settings:
            out = pair(k, mode, sigma)  # also the warm-up: textures, atlases and caches
            warped, mask = backward_warp(out["image2"], out["flow"], out["valid"])
            rows.append({
                "sequence": name,
                "size": list(size),
                "supersample": k,
                "mode": mode if k > 1 else "1x",
                "filter_sigma": sigma,
                "nrmse": nrmse(out["image1"], warped, mask),
                "paper_nrmse": presets.PAPER_NRMSE.get(name),
                "warp_fraction": float(mask.float().mean()),
                "refined_share": refined_share(scene, (0, 1), k, mode, device),
                "threads": torch.get_num_threads(),
            })  # fmt: skip
        times = [[] for _ in settings]
        for _ in range(repeats):
            for i, setting in enumerate(settings):
                start = time.perf_counter()
                pair(*setting)
                times[i].append((time.perf_counter() - start) * 1e3)
        for row, ms in zip(rows, times, strict=True):
            row["ms_per_pair"] = statistics.median(ms)
        base = next((row["ms_per_pair"] for row in rows if row["supersample"] == 1), None)
        for row in rows:
            row["ratio_to_k1"] = None if base is None else row["ms_per_pair"] / base
            refined = "" if row["refined_share"] is None else f", {100 * row['refined_share']:.2f} % refined"
            ratio = "" if base is None else f" ({row['ratio_to_k1']:.2f}x k=1)"
            print(
                f"images {name:>13} {size[1]}x{size[0]} k={row['supersample']} {row['mode']:>8} "
                f"filter={row['filter_sigma']:.1f}: NRMSE {row['nrmse']:.4f} (paper {row['paper_nrmse']}), "
                f"{row['ms_per_pair']:.0f} ms per pair{ratio} (flow + mask + two images, "
                f"{row['threads']} threads){refined}",
                flush=True,
            )
        results.extend(rows)
    print(json.dumps({"bench": "images", "results": results}))
    return results


def bench_images_all_pairs(
    cases,
    supersample: int,
    filter_sigma: float,
    device: str,
    size: tuple[int, int] = PAPER_SIZE,
    modes=("adaptive",),
) -> list[dict]:
    """Mean (and worst) NRMSE over every consecutive pair of each sequence at `size` (H, W), for each mode
    (when k > 1), with the mean share of pixels refined and a progress line; `filter_sigma` is the sigma of
    the Gaussian anti-aliasing filter, pixels."""
    from torchflow.evaluation.validate import backward_warp, nrmse
    from torchflow.scene.presets import paper_sequence
    from torchflow.truth import render_sequence

    size = check_size(size)
    sigma = _check_sigma(filter_sigma, "filter_sigma")
    results = []
    for name in cases:
        scene = paper_sequence(name, size=size)
        for k, mode in _image_settings([supersample], list(modes)):
            scores = []
            start = time.perf_counter()
            pairs = render_sequence(scene, outputs=("flow", "valid", "image1", "image2"), supersample=k,
                                    supersample_mode=mode, filter_sigma=sigma, device=device)  # fmt: skip
            for frame, out in pairs:
                warped, mask = backward_warp(out["image2"], out["flow"], out["valid"])
                scores.append(nrmse(out["image1"], warped, mask))
                progress = f"\r  {name} {mode}: pair {frame + 1}/{scene.num_frames - 1}"
                print(progress, end="", file=sys.stderr, flush=True)
            print(file=sys.stderr)
            row = {
                "sequence": name,
                "pairs": len(scores),
                "size": list(size),
                "supersample": k,
                "mode": mode if k > 1 else "1x",
                "filter_sigma": sigma,
                "mean_nrmse": statistics.mean(scores),
                "max_nrmse": max(scores),
                "first_nrmse": scores[0],
                "paper_nrmse": presets.PAPER_NRMSE.get(name),
                "refined_share": refined_share(scene, range(scene.num_frames), k, mode, device),
                "seconds": time.perf_counter() - start,
            }
            results.append(row)
            refined = "" if row["refined_share"] is None else f", {100 * row['refined_share']:.2f} % refined"
            print(
                f"images {name:>13} {size[1]}x{size[0]} all {row['pairs']} pairs, k={k} {row['mode']} "
                f"filter={sigma:.1f}: mean NRMSE {row['mean_nrmse']:.4f}, worst {row['max_nrmse']:.4f}, "
                f"first "
                f"{row['first_nrmse']:.4f} (paper, first pair: {row['paper_nrmse']}){refined}",
                flush=True,
            )
    print(json.dumps({"bench": "images-all-pairs", "results": results}))
    return results
