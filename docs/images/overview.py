"""The README's overview picture: frame t, its flow colours and its mask for the first pair of complex-S4T4.

Rendered at the paper's 640×480 (2× adaptive supersampling, the default) and halved with a Lanczos filter
into one 960×240 strip. Run from the repository root:

    python3 docs/images/overview.py --out docs/images/overview.png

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
from torchflow.tools.demo import MASK_COLOURS  # green valid, black sky, yellow leaves, red occluded

DEFAULT_OUT = Path("out/overview.png")


def overview() -> Image.Image:
    """The strip (frame t | flow colours | mask) at half the rendered size, as an RGB image."""
    scene = torchflow.presets.paper_sequence("complex-S4T4")
    pair = torchflow.render_pair(scene, 0, outputs=("image1", "flow", "mask", "valid"))
    frame = (pair["image1"] * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
    flow = torchflow.flow_to_color(pair["flow"], valid=pair["valid"]).permute(1, 2, 0).numpy()
    strip = Image.fromarray(np.concatenate((frame, flow, MASK_COLOURS[pair["mask"].numpy()]), axis=1))
    return strip.resize((strip.width // 2, strip.height // 2), Image.LANCZOS)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the PNG (default: %(default)s)")
    args = parser.parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    overview().save(args.out, optimize=True)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
