"""The outputs that `torchflow.data.export` adds to every pair when asked (`export(..., outputs=...)`,
`torchflow export --outputs`): which file each writes, from which `torchflow.truth.render_pair` outputs,
and how (the layout, units and invalid values are in `torchflow.data.export`'s module docstring).

Disparity is written in the KITTI 2015 disparity PNG encoding (`torchflow.io.kitti`), points, scene flow
and depth as float32 OpenEXR, class ids as uint16 PNG with the class table (`class_table()`) in
DIR/classes.json, object metadata as JSON.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from torchflow.errors import UserError
from torchflow.io import write_exr, write_exr_depth, write_exr_flow, write_kitti_disparity, write_png
from torchflow.io.atomic import write_bytes_atomic
from torchflow.scene.classes import class_table

EXTRA_OUTPUTS = {
    "disparity": "disp_0",
    "disparity_next": "disp_1",
    "disparity_mask": "disparity_mask",
    "flow_backward": "flow_backward",
    "image_right": "image_right",
    "class_id": "class_id",
    "points": "points",
    "scene_flow": "scene_flow",
    "depth_next": "depth_next",
    "objects": "objects",
}
"""--outputs name -> the kind (and folder) of the file it adds to every pair."""
STEREO_EXPORTS = frozenset({"disparity", "disparity_next", "disparity_mask", "image_right"})
"""The outputs that need a stereo rig (`baseline`)."""
RENDERED = {
    "disp_0": {"disparity"},
    "disp_1": {"disparity_next"},
    "disparity_mask": {"disparity_mask"},
    "flow_backward": {"flow_backward", "mask_backward", "valid_backward"},
    "class_id": {"class_id"},
    "points": {"points"},
    "scene_flow": {"scene_flow", "mask", "valid"},
    "depth_next": {"depth_next"},
    "objects": {"objects"},
}
"""Kind of an added file -> the `render_pair` outputs it is written from (the images aside)."""
CLASSES = "classes.json"
"""The class table of the class_id files, in the export folder."""
CLASS_TABLE_JSON = (json.dumps(class_table(), indent=1) + "\n").encode()


def parse_outputs(names: Sequence[str]) -> list[str]:
    """Added outputs, deduplicated, in `EXTRA_OUTPUTS` order, or a `UserError` naming the unknown ones."""
    if isinstance(names, str):
        raise UserError(f"outputs must be a sequence of names, got the string {names!r}")
    unknown = [n for n in names if n not in EXTRA_OUTPUTS]
    if unknown:
        raise UserError(f"unknown --outputs {','.join(unknown)}; choose from {','.join(EXTRA_OUTPUTS)}")
    return [n for n in EXTRA_OUTPUTS if n in set(names)]


def check_baseline(baseline, outputs: Sequence[str]) -> None:
    """`baseline`: None or a positive finite number of metres, given where a stereo output is asked for."""
    if baseline is not None and not (
        isinstance(baseline, (int, float)) and not isinstance(baseline, bool) and 0 < baseline < float("inf")
    ):
        raise UserError(f"baseline must be None (mono) or a positive number of metres, got {baseline!r}")
    stereo = [name for name in outputs if name in STEREO_EXPORTS]
    if stereo and baseline is None:
        raise UserError(
            f"outputs {','.join(stereo)} need a stereo camera: give a baseline (metres, e.g. 0.54)"
        )


def write_added(path: Path, kind: str, first: bool, pair: dict) -> None:
    """Write one file of an added output (`EXTRA_OUTPUTS`); `first`: of the pair's first frame."""
    if kind == "disp_0":
        write_kitti_disparity(path, pair["disparity"])
    elif kind == "disp_1":
        write_kitti_disparity(path, pair["disparity_next"])
    elif kind == "disparity_mask":
        write_png(path, pair["disparity_mask"].cpu().numpy().astype(np.uint8))
    elif kind == "flow_backward":
        write_exr_flow(path, pair["flow_backward"])
    elif kind == "image_right":
        write_png(path, to_uint8(pair["image_right1" if first else "image_right2"]))
    elif kind == "class_id":
        write_png(path, pair["class_id"].cpu().numpy().astype(np.uint16))
    elif kind in ("points", "scene_flow"):
        write_exr(path, dict(zip("XYZ", pair[kind].unbind(0), strict=True)))
    elif kind == "depth_next":
        write_exr_depth(path, pair["depth_next"])
    elif kind == "objects":
        objects = {
            key: value.tolist() if torch.is_tensor(value) else value for key, value in pair["objects"].items()
        }
        write_bytes_atomic(path, (json.dumps(objects, indent=1) + "\n").encode())
    else:
        raise AssertionError(f"no writer for kind {kind!r}")


def to_uint8(image: torch.Tensor) -> np.ndarray:
    """(3, H, W) float in [0, 1] -> (H, W, 3) uint8, rounded to nearest."""
    return image.clamp(0, 1).mul_(255).round_().to(torch.uint8).permute(1, 2, 0).contiguous().cpu().numpy()
