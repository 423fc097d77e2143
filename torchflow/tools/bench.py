"""The benchmarks behind `torchflow bench raster`, `flow`, `silhouettes` and `images` (`dataset` is in
bench_loader.py, `accuracy` in accuracy.py); each takes the (H, W) size to render at.

`raster` times the rasteriser on the demo driving view. Each case runs in a fresh subprocess so that its
peak resident memory is its own. Timings are medians over repeated runs after warm-up, in milliseconds
per frame; when open3d is importable, its Embree ray caster (`RaycastingScene.cast_rays`) is timed on
the same rays in the same subprocess.
"""

from __future__ import annotations

import json
import resource
import statistics
import subprocess
import sys
import time

import torch

from torchflow.errors import UserError
from torchflow.scene import presets

# name -> subdivision factor of the demo view (each triangle into n² triangles)
RASTER_CASES = {"3.4k": 1, "84k": 5, "970k": 17}


def _median_ms(fn, repeats: int, warmup: int = 10) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def raster_case(
    subdivision: int, repeats: int, device: str, with_open3d: bool, size: tuple[int, int] = (480, 640)
) -> dict:
    """Time one case in this process at `size` (H, W); returns a dict of figures."""
    from torchflow.raster import rasterize
    from torchflow.scene.demo_street import demo_scene
    from torchflow.view import FrameView

    view = FrameView.of(demo_scene(size=size, subdivide=subdivision), 0, device=device)
    verts, faces, face_object, solids = view.verts, view.faces, view.face_slot, view.face_solid
    rss_before = _peak_rss_mb()

    def run(face_solid=None):
        fragments = rasterize(verts, faces, view.intrinsics, face_object=face_object, face_solid=face_solid)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        return fragments

    result = {
        "triangles": int(faces.shape[0]),
        "size": [view.intrinsics.height, view.intrinsics.width],
        "device": device,
        "threads": torch.get_num_threads(),
        "torchflow_ms": _median_ms(run, repeats),
        "torchflow_solids_ms": _median_ms(lambda: run(solids), repeats),  # back faces of buildings skipped
        "covered_fraction": float(run().covered.float().mean()),
        "peak_rss_mb": _peak_rss_mb(),
        "rss_before_mb": rss_before,
    }
    if device.startswith("cuda"):
        result["peak_cuda_mb"] = torch.cuda.max_memory_allocated() / 2**20
    if with_open3d:
        result.update(_open3d_case(view, verts.cpu(), repeats))
    return result


def _open3d_case(view, verts, repeats: int) -> dict:
    try:
        import numpy as np
        import open3d as o3d
    except ImportError:
        return {}
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(verts.numpy().astype(np.float32)),
        o3d.core.Tensor(view.faces.numpy().astype(np.uint32)),
    )
    rx, ry = view.intrinsics.pixel_rays(torch.float32)
    dirs = torch.stack(torch.broadcast_tensors(rx[None, :], ry[:, None], torch.ones(())), -1)
    rays = o3d.core.Tensor(torch.cat((torch.zeros_like(dirs), dirs), -1).numpy())
    threads = torch.get_num_threads()
    return {"open3d_ms": _median_ms(lambda: scene.cast_rays(rays, nthreads=threads), repeats)}


def bench_raster(
    cases: list[str], repeats: int, device: str, with_open3d: bool = True, size: tuple[int, int] = (480, 640)
) -> list[dict]:
    """Run each case at `size` (H, W) in a subprocess and print a table and one JSON line."""
    results = []
    for name in cases:
        if name not in RASTER_CASES:
            raise UserError(f"unknown raster case {name!r}; choose from {', '.join(RASTER_CASES)}")
        code = (
            "import json, torchflow.tools.bench as b; "
            f"print(json.dumps(b.raster_case({RASTER_CASES[name]}, {repeats}, {device!r}, {with_open3d}, "
            f"{tuple(size)!r})))"
        )
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"raster case {name} failed:\n{proc.stderr}")
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        row["case"] = name
        if "open3d_ms" in row:
            row["ratio_vs_open3d"] = row["torchflow_ms"] / row["open3d_ms"]
        results.append(row)
        peer = (
            f"  open3d {row['open3d_ms']:7.1f} ms  ratio {row['ratio_vs_open3d']:.2f}"
            if "open3d_ms" in row
            else ""
        )
        print(
            f"raster {name:>5} ({row['triangles']:>7} triangles, {row['size'][1]}x{row['size'][0]}, "
            f"{row['device']}, {row['threads']} threads): torchflow {row['torchflow_ms']:7.1f} ms "
            f"(with face_solid {row['torchflow_solids_ms']:.1f} ms){peer}  "
            f"peak RSS {row['peak_rss_mb']:.0f} MB",
            flush=True,
        )
    print(json.dumps({"bench": "raster", "results": results}))
    return results


FLOW_CASES = ("S1T1", "complex-S4T4")
STEREO_PAIR_OUTPUTS = ("flow", "mask", "valid", "scene_flow", "disparity", "disparity_next", "disparity_mask",
                       "disparity_valid")  # fmt: skip


def _interleaved_medians_ms(fns, repeats: int, warmup: int = 10) -> list[float]:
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


def flow_case(
    name: str,
    repeats: int,
    device: str,
    size: tuple[int, int] = (480, 640),
    baseline: float = presets.KITTI_BASELINE,
) -> dict:
    """Time `render_pair` (flow + mask) and its two rasters for the first pair of a paper sequence at
    `size` (H, W), and the stereo pair: the same with scene flow, disparity at t and t + 1 and the right
    view's mask (`STEREO_PAIR_OUTPUTS`), which adds the right camera's raster of frame t, on a rig of
    `baseline` metres. The three are timed in turn, one run of each per round."""
    from torchflow.scene.presets import paper_sequence
    from torchflow.truth import render_pair
    from torchflow.view import FrameView

    scene = paper_sequence(name, size=size)
    stereo_scene = scene.with_baseline(baseline)
    faces = scene.geometry.faces

    def sync():
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    def pair():
        out = render_pair(scene, 0, outputs=("flow", "mask", "valid"), device=device)
        sync()
        return out

    def stereo_pair():
        out = render_pair(stereo_scene, 0, outputs=STEREO_PAIR_OUTPUTS, device=device)
        sync()
        return out

    def rasters():  # the two frame views render_pair makes, each rasterised once
        for frame in (0, 1):
            FrameView.of(scene, frame, device=device).fragments()
        sync()

    out = pair()
    magnitude = out["flow"].norm(dim=0)[out["valid"]]
    stereo_out = stereo_pair()
    pair_ms, stereo_ms, rasters_ms = _interleaved_medians_ms((pair, stereo_pair, rasters), repeats)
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
        "peak_rss_mb": _peak_rss_mb(),
    }


def bench_flow(
    cases: list[str],
    repeats: int,
    device: str,
    size: tuple[int, int] = (480, 640),
    baseline: float = presets.KITTI_BASELINE,
) -> list[dict]:
    """Time render_pair, mono and stereo, for each case at `size` (H, W) and print a line each plus one
    JSON line."""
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


def silhouettes_case(name: str, repeats: int, device: str, size: tuple[int, int] = (480, 640)) -> dict:
    """Time `raster.antialias` on frame 0 of a paper sequence at `size` (H, W): the pass alone, and
    rasterize + interpolated colours + antialias forward and backward (the cost of an image with silhouette
    gradients)."""
    from torchflow.raster import antialias, edge_topology, interpolate, rasterize
    from torchflow.scene.presets import paper_sequence
    from torchflow.view import FrameView

    scene = paper_sequence(name, size=size)
    geometry = scene.geometry
    faces = geometry.faces.to(device)
    base = FrameView.of(scene, 0, device=device).verts
    colours = torch.rand(base.shape[0], 3, device=device, generator=torch.Generator(device).manual_seed(0))
    topology_ms = _median_ms(lambda: edge_topology(faces, base, geometry.vert_slot.to(device)), repeats, 2)
    topology = edge_topology(faces, base, geometry.vert_slot.to(device))
    fragments = rasterize(base, faces, scene.intrinsics)
    colour = interpolate(colours, fragments, faces)

    def sync():
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    def blend():
        antialias(colour, fragments, base, faces, scene.intrinsics, topology=topology)
        sync()

    def forward(verts):
        frags = rasterize(verts, faces, scene.intrinsics)
        return antialias(interpolate(colours, frags, faces), frags, verts, faces, scene.intrinsics,
                         topology=topology)  # fmt: skip

    def plain():
        verts = base.clone().requires_grad_(True)
        frags = rasterize(verts, faces, scene.intrinsics)
        interpolate(colours, frags, faces).sum().backward()
        sync()

    def with_silhouettes():
        verts = base.clone().requires_grad_(True)
        forward(verts).sum().backward()
        sync()

    changed = int((forward(base) != colour).any(-1).sum())
    return {
        "sequence": name,
        "triangles": int(faces.shape[0]),
        "size": list(size),
        "device": device,
        "threads": torch.get_num_threads(),
        "topology_ms": topology_ms,
        "antialias_ms": _median_ms(blend, repeats),
        "backward_plain_ms": _median_ms(plain, repeats),
        "backward_silhouettes_ms": _median_ms(with_silhouettes, repeats),
        "blended_pixels": changed,
    }


def bench_silhouettes(
    cases: list[str], repeats: int, device: str, size: tuple[int, int] = (480, 640)
) -> list[dict]:
    """Time the silhouette pass for each case at `size` (H, W); a line each plus one JSON line."""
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
    return [(k, mode) for k in supersamples for mode in (modes if k > 1 else modes[:1])]


def _refined_share(scene, frames, k: int, mode: str, device: str) -> float | None:
    """Mean share of the pixels that adaptive supersampling refines over `frames` (None for k = 1 or
    full supersampling)."""
    if k == 1 or mode != "adaptive":
        return None
    from torchflow.render.supersample import refined_pixels
    from torchflow.view import FrameView

    shares = [float(refined_pixels(FrameView.of(scene, f, device=device), k).float().mean()) for f in frames]
    return statistics.mean(shares)


def bench_images(
    cases,
    supersamples,
    sigmas,
    repeats: int,
    device: str,
    size: tuple[int, int] = (480, 640),
    modes=("adaptive", "full"),
) -> list[dict]:
    """NRMSE of the back-warped first pair, ms per pair (flow, mask and both images) and the share of
    pixels refined for each supersampling factor k, mode (k > 1: "adaptive", "full") and blur, at
    `size` (H, W). The settings of one sequence are timed in turn within every repeat, so that they
    share the machine's state; the median over the repeats is reported, with its ratio to k = 1 (the
    first setting) when there is one."""
    from torchflow.evaluation.validate import backward_warp, nrmse
    from torchflow.scene.presets import paper_sequence
    from torchflow.truth import render_pair

    settings = [(k, mode, sigma) for k, mode in _image_settings(supersamples, modes) for sigma in sigmas]
    results = []
    for name in cases:
        scene = paper_sequence(name, size=size)

        def pair(k, mode, sigma, scene=scene):
            return render_pair(scene, 0, outputs=IMAGE_OUTPUTS, supersample=k, supersample_mode=mode,
                               blur_sigma=sigma, device=device)  # fmt: skip

        rows = []
        for k, mode, sigma in settings:
            out = pair(k, mode, sigma)  # also the warm-up: textures, atlases and caches
            warped, mask = backward_warp(out["image2"], out["flow"], out["valid"])
            rows.append({
                "sequence": name,
                "size": list(size),
                "supersample": k,
                "mode": mode if k > 1 else "1x",
                "blur_sigma": sigma,
                "nrmse": nrmse(out["image1"], warped, mask),
                "paper_nrmse": presets.PAPER_NRMSE.get(name),
                "warp_fraction": float(mask.float().mean()),
                "refined_share": _refined_share(scene, (0, 1), k, mode, device),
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
                f"blur={row['blur_sigma']:.1f}: NRMSE {row['nrmse']:.4f} (paper {row['paper_nrmse']}), "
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
    sigma: float,
    device: str,
    size: tuple[int, int] = (480, 640),
    modes=("adaptive",),
) -> list[dict]:
    """Mean (and worst) NRMSE over every consecutive pair of each sequence at `size` (H, W), for each mode
    (when k > 1), with the mean share of pixels refined and a progress line."""
    from torchflow.evaluation.validate import backward_warp, nrmse
    from torchflow.scene.presets import paper_sequence
    from torchflow.truth import render_sequence

    results = []
    for name in cases:
        scene = paper_sequence(name, size=size)
        for k, mode in _image_settings([supersample], list(modes)):
            scores = []
            start = time.perf_counter()
            pairs = render_sequence(scene, outputs=("flow", "valid", "image1", "image2"), supersample=k,
                                    supersample_mode=mode, blur_sigma=sigma, device=device)  # fmt: skip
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
                "blur_sigma": sigma,
                "mean_nrmse": statistics.mean(scores),
                "max_nrmse": max(scores),
                "first_nrmse": scores[0],
                "paper_nrmse": presets.PAPER_NRMSE.get(name),
                "refined_share": _refined_share(scene, range(scene.num_frames), k, mode, device),
                "seconds": time.perf_counter() - start,
            }
            results.append(row)
            refined = "" if row["refined_share"] is None else f", {100 * row['refined_share']:.2f} % refined"
            print(
                f"images {name:>13} {size[1]}x{size[0]} all {row['pairs']} pairs, k={k} {row['mode']} "
                f"blur={sigma:.1f}: mean NRMSE {row['mean_nrmse']:.4f}, worst {row['max_nrmse']:.4f}, first "
                f"{row['first_nrmse']:.4f} (paper, first pair: {row['paper_nrmse']}){refined}",
                flush=True,
            )
    print(json.dumps({"bench": "images-all-pairs", "results": results}))
    return results
