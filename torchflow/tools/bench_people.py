"""`torchflow bench people`: what deforming people cost. A pair of a scene file with people (by default
scenes/crossing.toml) against the very same scene with every deformation switched off
(`deformation=None` on every object: the people then move rigidly in their bind pose), in one run.

Both are timed in turn, round after round (`interleaved_medians_ms`, so that a slow spell of a shared
machine slows both alike): `render_pair(scene, frame)` with the default outputs (flow, mask, valid) at
each of `frames`, as ms per pair (medians, averaged over the frames), and their ratio. Beside them, the
vertex work alone: `Scene.object_verts` of both frames of a pair (every skin evaluated twice), ms per
pair.
"""

from __future__ import annotations

import json
import statistics
from dataclasses import replace

import torch

from torchflow.arguments import PAPER_SIZE, check_size
from torchflow.scene import load_scene
from torchflow.tools.bench_timing import interleaved_medians_ms, synchronize
from torchflow.truth import render_pair

__all__ = ["FRAMES", "SCENE", "bench_people", "rigid_copy"]

SCENE = "scenes/crossing.toml"
FRAMES = (0, 23, 46)


def rigid_copy(scene):
    """The scene with every object's deformation switched off (None)."""
    return replace(scene, objects=tuple(replace(o, deformation=None) for o in scene.objects))


def bench_people(path=SCENE, frames=FRAMES, repeats: int = 5, device: str = "cpu", size=PAPER_SIZE) -> dict:
    """Time a pair of the scene file at `path`, deforming and rigid, at `size` (H, W); print a line and a
    JSON line, and return the figures.

    Args:
        path: a scene file.
        frames: the pairs' first frames.
        repeats: timed rounds (after one untimed round).
        device: where to render.
        size: (H, W) of the images (the scene's camera rescaled to it).
    """
    size = check_size(size)
    scene = load_scene(path)
    scene = scene.with_intrinsics(scene.intrinsics.scaled(size))
    rigid = rigid_copy(scene)

    def pair(s, frame):
        def run():
            render_pair(s, frame, device=device)
            synchronize(device)

        return run

    on, off, verts = [], [], []
    for frame in frames:
        deforming, still = interleaved_medians_ms([pair(scene, frame), pair(rigid, frame)], repeats, warmup=1)
        on.append(deforming)
        off.append(still)
        verts += interleaved_medians_ms([lambda f=frame: (scene.object_verts(f), scene.object_verts(f + 1))],
                                        repeats, warmup=1)  # fmt: skip
    row = {
        "scene": str(path),
        "size": list(size),
        "device": device,
        "threads": torch.get_num_threads(),
        "triangles": int(scene.geometry.faces.shape[0]),
        "deforming_objects": sum(o.deformation is not None for o in scene.objects),
        "deforming_vertices": sum(o.mesh.verts.shape[0] for o in scene.objects if o.deformation is not None),
        "frames": list(frames),
        "deformation_ms_per_pair": statistics.mean(on),
        "rigid_ms_per_pair": statistics.mean(off),
        "ratio": statistics.mean(on) / statistics.mean(off),
        "vertex_work_ms_per_pair": statistics.mean(verts),
    }
    print(
        f"people {path} ({row['deforming_objects']} deforming objects, {row['deforming_vertices']} vertices; "
        f"{size[1]}x{size[0]}, {device}, {row['threads']} threads): deformation on "
        f"{row['deformation_ms_per_pair']:.1f} ms per pair, off {row['rigid_ms_per_pair']:.1f} ms, ratio "
        f"{row['ratio']:.3f}; vertex work {row['vertex_work_ms_per_pair']:.1f} ms per pair",
        flush=True,
    )
    print(json.dumps({"bench": "people", "results": [row]}))
    return row
