"""The picture of docs/street-content.md's vehicles, seen from the right sidewalk across the paper's street
(a 90° lens): a car turning left (its front wheels steered, every wheel rolling), a van and a truck
driving, and a row of parked vehicles (a bus among them) on the far sidewalk; frame 0, frame 3 (1/8 s
later: the wheels' hubs have turned) and the class map of frame 0, side by side (320×240 each, 2×
adaptive supersampling, the default). Run from the repository root:

    python3 docs/images/vehicles.py --out docs/images/vehicles.png

The picture is the same to the byte on every run (builders, render, colours and PNG encoding are
deterministic).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import torch
from PIL import Image

import torchflow
from torchflow.camera import Intrinsics
from torchflow.scene import CameraRig, Scene, SceneObject, transforms
from torchflow.scene.builders.vehicles import build_vehicle
from torchflow.scene.classes import class_palette
from torchflow.scene.textures import default_textures
from torchflow.scene.trajectory import CameraAxes, ConstantVelocity, Keyframes, Static
from torchflow.scene.urban import street

DEFAULT_OUT = Path("out/vehicles.png")
SIZE = (240, 320)


def turning(radius: float, speed: float, start, seconds: float = 2.0) -> Keyframes:
    """A left turn on a circle of `radius` from `start` (x, y) heading +x, keyed every 0.05 s."""
    w = speed / radius
    times = [k * 0.05 for k in range(round(seconds / 0.05) + 1)]
    poses = [
        transforms.rigid(
            transforms.rotation_zyx(math.degrees(w * t)),
            (start[0] + radius * math.sin(w * t), start[1] + radius - radius * math.cos(w * t), 0.0),
        )
        for t in times
    ]
    return Keyframes(times, poses)


def scene() -> Scene:
    objects = [SceneObject("street", street(seed=4), 0)]
    movers = [
        ("car", 1, turning(9.0, 4.0, (19.5, -1.75))),
        ("van", 2, ConstantVelocity((26.5, 1.75, 0.0), (-4.0, 0.0, 0.0), 180.0)),
        ("truck", 4, ConstantVelocity((16.5, 1.75, 0.0), (-4.0, 0.0, 0.0), 180.0)),
    ]
    for kind, seed, path in movers:
        objects.append(build_vehicle(kind, seed).scene_object(kind, len(objects), path))
    x = 6.0
    for kind, seed in (("bus", 2), ("car", 3), ("van", 4), ("car", 5)):  # parked on the far sidewalk
        vehicle = build_vehicle(kind, seed)
        length, width, _ = vehicle.size
        place = Static((x + length / 2, 3.5 + 0.3 + width / 2, 0.15), yaw_deg=180.0)
        objects.append(vehicle.scene_object(f"parked-{kind}", len(objects), place))
        x += length + 1.5
    lens = Intrinsics(fx=160.0, fy=160.0, cx=160.0, cy=120.0, width=SIZE[1], height=SIZE[0])
    camera = CameraRig(lens, CameraAxes(Static((20.0, -6.0, 1.5), yaw_deg=90.0, pitch_deg=-2.0)))
    return Scene(tuple(objects), camera, num_frames=4, textures=default_textures(2))


def strip() -> Image.Image:
    """(frame 0 | frame 3 | class map of frame 0) as one RGB image."""
    world = scene()
    first = torchflow.render_pair(world, 0, outputs=("image1", "image2", "class_id"), step=3)
    frames = [(first[k] * 255).round().to(torch.uint8).permute(1, 2, 0).numpy() for k in ("image1", "image2")]
    classes = class_palette()[first["class_id"]].numpy()
    return Image.fromarray(np.concatenate((*frames, classes), axis=1))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the PNG (default: %(default)s)")
    args = parser.parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    strip().save(args.out, optimize=True)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
