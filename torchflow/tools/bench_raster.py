"""`torchflow bench raster`: the rasteriser on the demo driving view, subdivided to more triangles, or on a
frame of a scene file (`--scene FILE`, e.g. scenes/street.toml, rendered at the bench's size).

Each case runs in a fresh subprocess so that its peak resident memory is its own. Timings are medians
over repeated runs after warm-up, in milliseconds per frame; when open3d is importable, its Embree ray
caster (`RaycastingScene.cast_rays`) is timed on the same rays in the same subprocess, and each line
ends with torchflow's time over Open3D's, without and with the buildings' solids (`face_solid`, as the
renderer rasterises): ratios from one process hold better than times on a loaded machine.
"""

from __future__ import annotations

import json
import subprocess
import sys

import torch

from torchflow.arguments import PAPER_SIZE, check_size, is_int
from torchflow.errors import UserError
from torchflow.tools.bench_timing import median_ms, peak_rss_mb, synchronize

__all__ = ["RASTER_CASES", "bench_raster", "raster_case"]

RASTER_CASES = {"3.4k": 1, "84k": 5, "970k": 17}
"""Case name -> subdivision factor of the demo view (each triangle into n² triangles)."""


def raster_case(
    subdivision: int,
    repeats: int,
    device: str,
    with_open3d: bool,
    size: tuple[int, int] = PAPER_SIZE,
    scene_file: str | None = None,
    frame: int = 0,
) -> dict:
    """Time one case in this process at `size` (H, W): the demo view subdivided by `subdivision`, or
    frame `frame` of the scene file `scene_file` (its camera scaled to `size`); returns a dict of figures."""
    from torchflow.raster import rasterize
    from torchflow.scene.demo_street import demo_scene
    from torchflow.view import FrameView

    if scene_file is None:
        scene = demo_scene(size=size, subdivide=subdivision)
    else:
        from torchflow.arguments import check_frame
        from torchflow.scene import load_scene

        scene = load_scene(scene_file)
        scene = scene.with_intrinsics(scene.intrinsics.scaled(size))
        check_frame(frame, last=scene.num_frames - 1, what="the scene's frames")
    view = FrameView.of(scene, frame, device=device)
    verts, faces, face_object, solids = view.verts, view.faces, view.face_slot, view.face_solid
    rss_before = peak_rss_mb()

    def run(face_solid=None):
        fragments = rasterize(verts, faces, view.intrinsics, face_object=face_object, face_solid=face_solid)
        synchronize(device)
        return fragments

    result = {
        "triangles": int(faces.shape[0]),
        "size": [view.intrinsics.height, view.intrinsics.width],
        "device": device,
        "threads": torch.get_num_threads(),
        "torchflow_ms": median_ms(run, repeats),
        "torchflow_solids_ms": median_ms(lambda: run(solids), repeats),  # back faces of buildings skipped
        "covered_fraction": float(run().covered.float().mean()),
        "peak_rss_mb": peak_rss_mb(),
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
    return {"open3d_ms": median_ms(lambda: scene.cast_rays(rays, nthreads=threads), repeats)}


def bench_raster(
    cases: list[str],
    repeats: int,
    device: str,
    with_open3d: bool = True,
    size: tuple[int, int] = PAPER_SIZE,
    scene: str | None = None,
    frame: int = 0,
) -> list[dict]:
    """Run each case at `size` (H, W) in a subprocess and print a table and one JSON line; with `scene`
    (a scene file's path) the one case is its frame `frame`, named by the file, and `cases` is not used."""
    size = check_size(size)
    if scene is not None:
        from pathlib import Path

        if not Path(scene).is_file():
            raise FileNotFoundError(f"scene file {scene!r} not found")
        if not is_int(frame) or frame < 0:
            raise UserError(f"frame must be an int >= 0, got {frame!r}")
        cases = [Path(scene).name]
    results = []
    for name in cases:
        if scene is None and name not in RASTER_CASES:
            raise UserError(f"unknown raster case {name!r}; choose from {', '.join(RASTER_CASES)}")
        subdivision = RASTER_CASES[name] if scene is None else 1
        code = (
            "import json, torchflow.tools.bench_raster as b; "
            f"print(json.dumps(b.raster_case({subdivision}, {repeats}, {device!r}, {with_open3d}, "
            f"{tuple(size)!r}, {scene!r}, {frame!r})))"
        )
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"raster case {name} failed:\n{proc.stderr}")
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        row["case"] = name
        if "open3d_ms" in row:
            row["ratio_vs_open3d"] = row["torchflow_ms"] / row["open3d_ms"]
            row["ratio_solids_vs_open3d"] = row["torchflow_solids_ms"] / row["open3d_ms"]
        results.append(row)
        peer = (
            f"  open3d {row['open3d_ms']:7.1f} ms  ratio {row['ratio_vs_open3d']:.2f} "
            f"(with face_solid {row['ratio_solids_vs_open3d']:.2f})"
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
