"""docs/stereo.md's picture: the first frame of complex-S4T4 seen by a stereo rig of KITTI's 0.54 m baseline.

Top: the left and the right camera's images of frame 0. Bottom: the disparity fx · B / z on the left grid
(grey, white at the largest, black on sky) and where the right camera sees each left pixel's point (the
right view's mask: green seen, yellow leaves the right image, red occluded in the right view, black sky).
Rendered at the paper's 640×480 and halved with a Lanczos filter. Run from the repository root:

    python3 docs/images/stereo.py --out docs/images/stereo.png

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
from torchflow.scene.presets import KITTI_BASELINE
from torchflow.tools.demo import MASK_COLOURS  # green valid, black sky, yellow leaves, red occluded

DEFAULT_OUT = Path("out/stereo.png")
OUTPUTS = ("image1", "image_right1", "disparity", "disparity_mask")


def _rgb(image: torch.Tensor) -> np.ndarray:
    return (image * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()


def stereo_picture() -> tuple[Image.Image, float]:
    """The 2 × 2 grid at half the rendered size, and the largest disparity in pixels."""
    scene = torchflow.presets.paper_sequence("complex-S4T4", baseline=KITTI_BASELINE)
    pair = torchflow.render_pair(scene, 0, outputs=OUTPUTS)
    disparity = pair["disparity"].nan_to_num(0.0)
    largest = float(disparity.max())
    grey = (disparity / largest * 255).round().to(torch.uint8).numpy()
    top = np.concatenate((_rgb(pair["image1"]), _rgb(pair["image_right1"])), axis=1)
    bottom = np.concatenate(
        (np.repeat(grey[..., None], 3, axis=2), MASK_COLOURS[pair["disparity_mask"].numpy()]), 1
    )
    grid = Image.fromarray(np.concatenate((top, bottom), axis=0))
    return grid.resize((grid.width // 2, grid.height // 2), Image.LANCZOS), largest


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the PNG (default: %(default)s)")
    args = parser.parse_args(argv)
    picture, largest = stereo_picture()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    picture.save(args.out, optimize=True)
    print(f"wrote {args.out}: largest disparity {largest:.2f} px")
    return 0


if __name__ == "__main__":
    sys.exit(main())
