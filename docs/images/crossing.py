"""The picture of docs/people.md: scenes/crossing.toml's pair at frame 24, frame t beside its flow
colours and its class map (320×240 each, 2× adaptive supersampling, the default). Run from the
repository root:

    python3 docs/images/crossing.py --out docs/images/crossing.png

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
from torchflow.scene import load_scene
from torchflow.scene.classes import class_palette

DEFAULT_OUT = Path("out/crossing.png")
SCENE = Path(__file__).resolve().parents[2] / "scenes" / "crossing.toml"
FRAME = 24
SIZE = (240, 320)


def crossing_picture() -> Image.Image:
    """(frame t | flow colours | class map) as one RGB image."""
    scene = load_scene(SCENE)
    scene = scene.with_intrinsics(scene.intrinsics.scaled(SIZE))
    pair = torchflow.render_pair(scene, FRAME, outputs=("image1", "flow", "valid", "class_id"))
    frame = (pair["image1"] * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
    flow = torchflow.flow_to_color(pair["flow"], valid=pair["valid"]).permute(1, 2, 0).numpy()
    classes = class_palette()[pair["class_id"]].numpy()
    return Image.fromarray(np.concatenate((frame, flow, classes), axis=1))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the PNG (default: %(default)s)")
    args = parser.parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    crossing_picture().save(args.out, optimize=True)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
