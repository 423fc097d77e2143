"""docs/factors.md's picture: frame 1 of complex-S4T4 plain and under each factor, at 320×240.

Eight tiles in two rows, in reading order (`TILES`): plain, fog 0.02 /m, motion blur (shutter 0.5), noise
0.02, exposure +0.5 stop a frame, dusk 1, sun shadows 1, specular 0.5 with a half-wet road (the strengths of
`torchflow.scene.presets.FACTOR_STRENGTHS`, set by keyword on `paper_sequence`). Frame 1, the pair's second
image, is the one that shows a change of exposure (frame 0 keeps its own). Every tile has the same ground
truth. Run from the repository root:

    python3 docs/images/factors.py --out docs/images/factors.png

The picture is the same to the byte on every run (render, noise seeded by (seed, frame, camera), and PNG
encoding are deterministic; the tiles carry no text, whose pixels would depend on the fonts installed).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
from PIL import Image

import torchflow

DEFAULT_OUT = Path("out/factors.png")
SIZE = (240, 320)  # (H, W) of a tile
TILES = (
    ("plain", {}),
    ("fog 0.02", {"fog": 0.02}),
    ("blur 0.5", {"blur": 0.5}),
    ("noise 0.02", {"noise": 0.02}),
    ("exposure 0.5", {"exposure": 0.5}),
    ("dusk 1", {"dusk": 1.0}),
    ("shadows 1", {"shadows": 1.0}),
    ("specular 0.5, wet 0.5", {"specular": 0.5, "wet": 0.5}),
)
"""(label, keyword strengths of `paper_sequence`) of each tile, in reading order."""


def tile(strengths: dict[str, float]) -> np.ndarray:
    """(H, W, 3) uint8 frame 1 of complex-S4T4 with `strengths` set."""
    height, width = SIZE
    scene = torchflow.presets.paper_sequence("complex-S4T4", size=(height, width), **strengths)
    image = torchflow.render_pair(scene, 0, outputs=("image2",))["image2"]
    return (image * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()


def factors_picture() -> Image.Image:
    """The tiles in two rows of four."""
    tiles = [tile(strengths) for _, strengths in TILES]
    rows = [np.concatenate(tiles[k : k + 4], axis=1) for k in (0, 4)]
    return Image.fromarray(np.concatenate(rows, axis=0))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the PNG (default: %(default)s)")
    args = parser.parse_args(argv)
    picture = factors_picture()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    picture.save(args.out, optimize=True)
    print(f"wrote {args.out}: " + ", ".join(label for label, _ in TILES))
    return 0


if __name__ == "__main__":
    sys.exit(main())
