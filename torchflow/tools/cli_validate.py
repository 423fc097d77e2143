"""`torchflow validate IMAGE1 IMAGE2 FLOW`: the back-warp NRMSE of a flow against its two frames, with
the readers of the files it takes (PNG frames; .flo, KITTI PNG or EXR flow)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch

from torchflow.errors import UserError
from torchflow.tools.cli_args import command

__all__ = ["add_validate", "cmd_validate", "error_image", "existing_file", "read_flow", "read_image"]


def existing_file(path: str, role: str) -> Path:
    """`path` as a Path, or a UserError naming `role` (IMAGE1, FLOW, ...) if no such file exists."""
    file = Path(path)
    if not file.is_file():
        raise UserError(f"{role} {path}: no such file")
    return file


def read_image(path: Path) -> torch.Tensor:
    """An 8- or 16-bit grey, RGB or RGBA PNG -> (C, H, W) float32 in [0, 1], C = 1 or 3 (alpha dropped)."""
    from torchflow.io.png import read_png

    array = read_png(path)
    scale = 255.0 if array.dtype == np.uint8 else 65535.0
    planes = array[:, :, None] if array.ndim == 2 else array[:, :, :3]  # H×W×C
    return torch.from_numpy(np.ascontiguousarray(planes.transpose(2, 0, 1), np.float32) / np.float32(scale))


def read_flow(path: Path) -> tuple[torch.Tensor, torch.Tensor | None]:
    """A .flo (unknown -> NaN), KITTI flow .png (with its valid channel) or .exr ("u", "v") file by extension.

    Returns (2, H, W) float32 flow and an (H, W) bool valid mask, or None where NaN marks invalid pixels.
    """
    from torchflow.io import read_exr_flow, read_flo, read_kitti_flow

    suffix = path.suffix.lower()
    if suffix == ".flo":
        return read_flo(path, unknown_to_nan=True), None
    if suffix == ".png":
        return read_kitti_flow(path)
    if suffix == ".exr":
        return read_exr_flow(path), None
    raise UserError(f"FLOW {path}: unknown extension {path.suffix!r}; expected .flo, .png (KITTI) or .exr")


def error_image(image1: torch.Tensor, warped: torch.Tensor, mask: torch.Tensor) -> np.ndarray:
    """(H, W) uint8 per-pixel |image1 - warped|, mean over channels, 99th percentile over the mask -> 255.

    Black outside the mask. Where the 99th percentile is 0 the largest error maps to 255 instead.
    """
    error = (image1 - warped).abs().mean(0).numpy()
    inside = mask.numpy()
    error = np.where(inside, error, 0.0)
    top = float(np.percentile(error[inside], 99)) if inside.any() else 0.0
    top = top if top > 0 else (float(error.max()) if error.max() > 0 else 1.0)
    return np.round(np.clip(error / top, 0, 1) * 255).astype(np.uint8)


def cmd_validate(args) -> int:
    """`torchflow validate`: prints the NRMSE line; writes the images and metrics.json with --out."""
    from torchflow.evaluation.validate import backward_warp, nrmse
    from torchflow.io.atomic import write_bytes_atomic
    from torchflow.io.png import write_png
    from torchflow.viz import flow_to_color

    image1_path = existing_file(args.image1, "IMAGE1")
    image2_path = existing_file(args.image2, "IMAGE2")
    flow_path = existing_file(args.flow, "FLOW")
    out = args.out
    flow, valid = read_flow(flow_path)
    height, width = flow.shape[-2:]
    image1, image2 = read_image(image1_path), read_image(image2_path)
    for role, path, image in (("IMAGE1", image1_path, image1), ("IMAGE2", image2_path, image2)):
        if image.shape[-2:] != flow.shape[-2:]:
            raise UserError(
                f"{role} {path} is {image.shape[2]}x{image.shape[1]} but FLOW {flow_path} is {width}x{height}"
            )
    if image1.shape[0] != image2.shape[0]:
        kinds = {1: "grey", 3: "colour"}
        raise UserError(
            f"IMAGE1 {image1_path} is {kinds[image1.shape[0]]} but IMAGE2 {image2_path} is "
            f"{kinds[image2.shape[0]]}"
        )
    warped, mask = backward_warp(image2, flow, valid)
    score = nrmse(image1, warped, mask)
    pixels = int(mask.sum())
    if pixels == 0:
        raise UserError(
            f"FLOW {flow_path}: no pixel of IMAGE1 has a warp (every vector is unknown or leads outside "
            "IMAGE2), so there is no NRMSE to report"
        )
    if math.isnan(score):
        raise UserError(
            f"NRMSE is undefined: IMAGE1 {image1_path} has no contrast over the {pixels} pixels with a warp "
            "(its largest value equals its smallest, and the NRMSE divides the RMS error by their "
            "difference); validate on frames with some texture"
        )
    fraction = pixels / (height * width)
    line = (
        f"NRMSE {score:.6f} over {pixels} pixels ({fraction * 100:.1f}% of {width}x{height} have a warp); "
        f"image1 {image1_path}, image2 {image2_path}, flow {flow_path}"
    )
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        warped_8bit = np.round(warped.clamp(0, 1).numpy() * 255).astype(np.uint8)  # C×H×W
        write_png(
            out / "warped.png",
            warped_8bit[0] if warped_8bit.shape[0] == 1 else warped_8bit.transpose(1, 2, 0),
        )
        write_png(out / "error.png", error_image(image1, warped, mask))
        write_png(out / "flow_color.png", flow_to_color(flow, valid=valid).permute(1, 2, 0).numpy())
        metrics = {
            "nrmse": score,
            "pixels": pixels,
            "fraction": fraction,
            "image1": str(image1_path),
            "image2": str(image2_path),
            "flow": str(flow_path),
        }
        write_bytes_atomic(out / "metrics.json", (json.dumps(metrics, indent=2) + "\n").encode())
        line += f"; wrote warped.png, error.png, flow_color.png, metrics.json to {out}"
    print(line)
    return 0


def add_validate(sub) -> None:
    """The `validate` subcommand."""
    validate = command(
        sub, "validate", "back-warp IMAGE2 onto IMAGE1 with FLOW; report the NRMSE where the warp exists",
        cmd_validate,
    )  # fmt: skip
    validate.add_argument("image1", metavar="IMAGE1", help="frame t, PNG (8- or 16-bit grey, RGB or RGBA)")
    validate.add_argument("image2", metavar="IMAGE2", help="frame t + 1, PNG like IMAGE1")
    validate.add_argument(
        "flow",
        metavar="FLOW",
        help="forward flow t -> t + 1: Middlebury .flo, KITTI flow .png or .exr (u, v)",
    )
    validate.add_argument(
        "--out", default=None, metavar="DIR",
        help="folder (created) for warped.png, error.png, flow_color.png and metrics.json",
    )  # fmt: skip
