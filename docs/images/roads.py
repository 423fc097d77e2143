"""The picture of docs/street-content.md's Roads: the first pair of three drives through the street
layouts, each row frame t, its flow colours and its class map (320×240 each, 2× adaptive supersampling,
the default): docs/images/roads.toml (a curve of radius 40 m through 70°, the camera in its lane coming to the
crosswalk, an oncoming car in the other lane), then an X junction with crosswalks seen from its approach
(a car ahead turning right), then the same junction halfway through the camera's left turn. Run from the
repository root:

    python3 docs/images/roads.py --out docs/images/roads.png

The picture is the same to the byte on every run (render, colours and PNG encoding are deterministic).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
from PIL import Image

import torchflow
from torchflow.scene import CameraAxes, CameraRig, LanePath, Scene, SceneObject, load_scene
from torchflow.scene.builders.roads import RoadLayout, road, route
from torchflow.scene.classes import class_palette
from torchflow.scene.presets import paper_intrinsics
from torchflow.scene.textures import default_textures
from torchflow.scene.urban import vehicle

DEFAULT_OUT = Path("out/roads.png")
SCENE = Path(__file__).resolve().parent / "roads.toml"
SIZE = (240, 320)


def junction(turn: str, start_m: float) -> Scene:
    """An X junction with crosswalks, the camera driving `turn` from `start_m` at 6 m/s, a car ahead of it
    turning right."""
    layout = RoadLayout("x_junction", crosswalks=True)
    crossing = LanePath(route(layout, "right", -1.75), 4.0, 36.0)  # turning right into the near arm
    objects = (SceneObject("road", road(layout, 3), 0), SceneObject("car", vehicle(), 1, crossing))
    camera = CameraAxes(LanePath(route(layout, turn), 6.0, start_m, 1.5))
    rig = CameraRig(paper_intrinsics(SIZE), camera)
    return Scene(objects, rig, 2, 24.0, textures=default_textures(2))


def row(scene: Scene) -> np.ndarray:
    """(frame t | flow colours | class map) of the scene's first pair."""
    pair = torchflow.render_pair(scene, 0, outputs=("image1", "flow", "valid", "class_id"))
    frame = (pair["image1"] * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
    flow = torchflow.flow_to_color(pair["flow"], valid=pair["valid"]).permute(1, 2, 0).numpy()
    classes = class_palette()[pair["class_id"]].numpy()
    return np.concatenate((frame, flow, classes), axis=1)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the PNG (default: %(default)s)")
    args = parser.parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    rows = [row(load_scene(SCENE)), row(junction("straight", 22.0)), row(junction("left", 49.0))]
    Image.fromarray(np.concatenate(rows, axis=0)).save(args.out, optimize=True)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
