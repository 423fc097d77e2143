"""A torch Dataset over folders of frames and ground-truth flow: `torchflow export` output and MPI Sintel.

Two layouts are read (frame numbers are the digits at the end of a file's stem):

- `torchflow export` (`torchflow.data.export`): DIR/<sequence>/image/*.png, with the flow of pair k in
  flow_exr/*.exr, flow/*.flo or flow_kitti/*.png (the first found, in that order), and the folders of the
  other outputs where present (mask/, depth/, object_id/, flow_backward/, mask_backward/, face_id/,
  image_linear/, depth_next/, points/, scene_flow/, scene_flow_backward/, class_id/, nonrigid/, objects/,
  disp_0/, disp_1/, disparity_mask/, image_right/, image_right_linear/). Pair k is frames k and k + step,
  the step of DIR/settings.json (1 without one).
- MPI Sintel (Butler et al., ECCV 2012): DIR/<pass>/<sequence>/*.png (pass "clean" by default) with
  DIR/flow/<sequence>/*.flo.

In Sintel, pair k is frame k and the next frame. A pair is listed when both images and a flow file of
frame k exist.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from torchflow.errors import MissingFileError, UserError
from torchflow.io import (
    read_exr,
    read_exr_depth,
    read_exr_flow,
    read_flo,
    read_kitti_disparity,
    read_kitti_flow,
    read_png,
)

__all__ = ["FlowFolderDataset"]

_FLOW_FOLDERS = (("flow_exr", ".exr"), ("flow", ".flo"), ("flow_kitti", ".png"))
_EXTRA_FOLDERS = {
    "mask": ".png",
    "depth": ".exr",
    "object_id": ".png",
    "disp_0": ".png",
    "disp_1": ".png",
    "disparity_mask": ".png",
    "flow_backward": ".exr",
    "mask_backward": ".png",
    "face_id": ".exr",
    "class_id": ".png",
    "points": ".exr",
    "scene_flow": ".exr",
    "scene_flow_backward": ".exr",
    "depth_next": ".exr",
    "flow_all": ".exr",
    "nonrigid": ".png",
    "objects": ".json",
}
"""Folder of a per-pair file of an export -> its extension (the file of pair k is frame k's)."""
_OBJECT_DTYPES = {
    "id": torch.int64,
    "class_id": torch.int64,
    "world_T_object": torch.float64,
    "camera_T_box": torch.float64,
    "box_size": torch.float64,
    "box_corners": torch.float64,
    "part_object": torch.int64,
    "object_T_part": torch.float64,
}
_FRAME_FOLDERS = {
    "image_right": (".png", "image_right1", "image_right2"),
    "image_linear": (".exr", "image1_linear", "image2_linear"),
    "image_right_linear": (".exr", "image_right1_linear", "image_right2_linear"),
}
"""Folder of a per-frame file of an export besides image/ -> its extension and the keys of a pair's two
frames."""
_NUMBER = re.compile(r"(\d+)$")


@dataclass(frozen=True)
class _Pair:
    sequence: str
    frame: int
    image1: Path
    image2: Path
    flow: Path
    extras: dict[str, Path]
    """Folder in `_EXTRA_FOLDERS` -> the file of this pair, for those the folder holds."""
    frames: dict[str, tuple[Path, Path]]
    """Folder in `_FRAME_FOLDERS` -> the files of both frames of this pair, where both exist."""


class FlowFolderDataset(Dataset):
    """Map-style Dataset of the image pairs and ground truth in a folder (layouts in the module docstring).

    Args:
        root: the folder, e.g. the `--out` of `torchflow export` or MPI-Sintel's training/ folder.
        pass_name: Sintel layout only: the image pass folder ("clean" or "final").

    Each item is a dict with the keys of `torchflow.render_pair`:
        "image1", "image2": (3, H, W) float32 RGB in [0, 1] (grey images repeated to 3 channels).
        "flow": (2, H, W) float32 forward flow, u right, v down, in pixels; 0 where `valid` is False
            (the same convention as `SyntheticDrivingDataset`, so training loops see finite numbers).
        "valid": (H, W) bool: mask == 0 where a mask is stored, else the KITTI valid channel or finite flow.
        "mask": (H, W) uint8 codes, "depth": (H, W) float32 camera z of image1 (+inf sky),
            "object_id": (H, W) int64 (-1 sky): only where the folder holds them.
        The added outputs of an export, where present, as `SyntheticDrivingDataset` names them:
        "disparity", "disparity_next": (H, W) float32 pixels, 1/256 px steps, 0 invalid (disp_0/,
            disp_1/); "disparity_mask": (H, W) uint8 and "disparity_valid": (H, W) bool (disparity_mask/);
            "flow_backward": (2, H, W) float32, 0 where "valid_backward" is False (finite, and
            mask_backward == 0 where mask_backward/ holds "mask_backward": (H, W) uint8);
            "face_id": (H, W) int64 (-1 sky); "scene_flow_backward": (3, H, W) float32, 0 where NaN;
            "image1_linear", "image2_linear", "image_right1_linear", "image_right2_linear": (3, H, W)
            float32 linear RGB;
            "image_right1", "image_right2": (3, H, W) float32; "class_id": (H, W) int64;
            "points", "scene_flow": (3, H, W) float32, 0 where the file holds NaN; "flow_all": (2, H, W)
            float32, the motion of matched and unmatched points, 0 where the file holds NaN (sky, behind
            the camera: mask codes 1 and 4); "depth_next": (H, W)
            float32 (+inf sky); "objects": the dict of `torchflow.truth.render_pair`, lists as tensors.
        "meta": {"sequence": str, "frame": int (the number of image1's file)}.

    A pair whose files are not all one size (a folder that mixes exports) raises a `UserError` naming the
    files and their sizes when it is read.

    Example:
        >>> data = FlowFolderDataset("out/paper")  # doctest: +SKIP
        >>> data[0]["flow"].shape  # doctest: +SKIP
        torch.Size([2, 480, 640])
    """

    def __init__(self, root: str | os.PathLike, *, pass_name: str = "clean") -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise MissingFileError(f"FlowFolderDataset: no such folder {self.root}")
        if (self.root / "flow").is_dir() and (self.root / pass_name).is_dir():
            self.pairs = _sintel_pairs(self.root, pass_name)
        else:
            self.pairs = _export_pairs(self.root)
        if not self.pairs:
            raise UserError(
                f"FlowFolderDataset: no image pairs with flow under {self.root}; expected "
                f"<sequence>/image/*.png with <sequence>/flow/*.flo (or flow_exr, flow_kitti), or Sintel's "
                f"{pass_name}/<sequence>/*.png with flow/<sequence>/*.flo"
            )

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, index: int) -> dict:
        pair = self.pairs[index]
        item = {"image1": _read_image(pair.image1), "image2": _read_image(pair.image2)}
        valid = None
        if pair.flow.suffix == ".exr":
            flow = read_exr_flow(pair.flow)
        elif pair.flow.suffix == ".flo":
            flow = read_flo(pair.flow, unknown_to_nan=True)
        else:
            flow, valid = read_kitti_flow(pair.flow)
            flow = flow.masked_fill(~valid, float("nan"))
        for folder, paths in pair.frames.items():
            _, *keys = _FRAME_FOLDERS[folder]
            read = _read_image if folder == "image_right" else _read_linear
            item.update(zip(keys, map(read, paths), strict=True))
        for folder, path in pair.extras.items():
            item.update(_read_extra(folder, path))
        _check_sizes(pair, {**item, "flow": flow})
        if "mask" in item:
            valid = item["mask"] == 0
        if "mask_backward" in item:
            backward = item["mask_backward"] == 0
            item["valid_backward"] = (
                backward & item["valid_backward"] if "valid_backward" in item else backward
            )
            if "flow_backward" in item:
                item["flow_backward"] = torch.where(item["valid_backward"], item["flow_backward"], 0.0)
        valid = torch.isfinite(flow).all(0) if valid is None else valid & torch.isfinite(flow).all(0)
        item["flow"] = torch.where(valid, flow, 0.0)  # as SyntheticDrivingDataset: 0 where not valid
        item["valid"] = valid
        item["meta"] = {"sequence": pair.sequence, "frame": pair.frame}
        return item


_KEYS = {
    "mask": "mask", "depth": "depth", "object_id": "object_id", "disp_0": "disparity",
    "disp_1": "disparity_next", "disparity_mask": "disparity_mask", "flow_backward": "flow_backward",
    "class_id": "class_id", "points": "points", "scene_flow": "scene_flow", "depth_next": "depth_next",
    "mask_backward": "mask_backward", "face_id": "face_id", "scene_flow_backward": "scene_flow_backward",
}  # fmt: skip
"""Folder of an export -> the item key of its file (objects/ aside: not an image)."""


def _read_extra(folder: str, path: Path) -> dict:
    """The item entries of the file of an export folder (`_EXTRA_FOLDERS`)."""
    if folder in ("mask", "mask_backward"):
        return {folder: torch.from_numpy(read_png(path).astype(np.uint8))}
    if folder == "face_id":
        channels = read_exr(path)
        if "id" not in channels:
            raise UserError(f"{path}: face_id needs channel 'id', the file has {sorted(channels)}")
        return {"face_id": channels["id"].to(torch.int64) - 1}
    if folder == "depth":
        return {"depth": read_exr_depth(path)}
    if folder == "depth_next":
        return {"depth_next": read_exr_depth(path)}
    if folder == "object_id":
        return {"object_id": torch.from_numpy(read_png(path).astype(np.int64)) - 1}
    if folder == "class_id":
        return {"class_id": torch.from_numpy(read_png(path).astype(np.int64))}
    if folder == "nonrigid":
        return {"nonrigid": torch.from_numpy(read_png(path)) > 0}
    if folder in ("disp_0", "disp_1"):
        return {_KEYS[folder]: read_kitti_disparity(path)[0]}
    if folder == "disparity_mask":
        mask = torch.from_numpy(read_png(path).astype(np.uint8))
        return {"disparity_mask": mask, "disparity_valid": mask == 0}
    if folder == "flow_backward":
        flow = read_exr_flow(path)
        valid = torch.isfinite(flow).all(0)
        return {"flow_backward": torch.where(valid, flow, 0.0), "valid_backward": valid}
    if folder == "flow_all":
        return {"flow_all": read_exr_flow(path).nan_to_num(nan=0.0)}
    if folder in ("points", "scene_flow", "scene_flow_backward"):
        return {folder: _read_channels(path, "XYZ", folder).nan_to_num(nan=0.0)}
    if folder == "objects":
        try:
            objects = json.loads(path.read_bytes())
        except (UnicodeDecodeError, json.JSONDecodeError) as error:
            raise UserError(f"{path}: not valid JSON ({error})") from None
        if not isinstance(objects, dict):
            raise UserError(f"{path}: expected a JSON object of object metadata")
        return {"objects": {
            key: torch.tensor(value, dtype=_OBJECT_DTYPES[key]) if key in _OBJECT_DTYPES else value
            for key, value in objects.items()
        }}  # fmt: skip
    raise AssertionError(f"no reader for folder {folder!r}")


def _check_sizes(pair: _Pair, item: dict) -> None:
    """A UserError naming the files of `pair` and their sizes when they are not all one size."""
    files = [("image1", pair.image1), ("image2", pair.image2), ("flow", pair.flow)]
    files += [(_KEYS[folder], path) for folder, path in pair.extras.items() if folder in _KEYS]
    for folder, paths in pair.frames.items():
        files += zip(_FRAME_FOLDERS[folder][1:], paths, strict=True)
    sizes = {path: tuple(item[key].shape[-2:]) for key, path in files if key in item}
    if len(set(sizes.values())) > 1:
        listing = ", ".join(f"{path} {w}x{h}" for path, (h, w) in sizes.items())
        raise UserError(
            f"FlowFolderDataset: pair {pair.frame} of {pair.sequence} mixes image sizes (WxH): {listing}"
        )


def _numbered(folder: Path, suffix: str) -> dict[int, Path]:
    """Frame number -> path of the `*suffix` files in `folder` whose stem ends in digits (no dot-files)."""
    if not folder.is_dir():
        return {}
    files = {}
    for path in folder.iterdir():
        match = _NUMBER.search(path.stem)
        if path.suffix.lower() == suffix and not path.name.startswith(".") and match:
            files[int(match.group(1))] = path
    return files


def _pairs(
    sequence: str,
    images: dict[int, Path],
    flows: dict[int, Path],
    extras: dict[str, dict[int, Path]],
    per_frame: dict[str, dict[int, Path]],
    step: int = 1,
) -> list[_Pair]:
    pairs = []
    for k in sorted(images):
        if k + step in images and k in flows:
            files = {folder: numbered[k] for folder, numbered in extras.items() if k in numbered}
            frames = {
                folder: (numbered[k], numbered[k + step])
                for folder, numbered in per_frame.items()
                if k in numbered and k + step in numbered
            }
            pairs.append(_Pair(sequence, k, images[k], images[k + step], flows[k], files, frames))
    return pairs


def _export_step(root: Path) -> int:
    """The step of the export in `root` (its settings.json), 1 where it records none."""
    path = root / "settings.json"
    if not path.is_file():
        return 1
    try:
        step = json.loads(path.read_bytes()).get("step", 1)
    except (UnicodeDecodeError, json.JSONDecodeError, AttributeError):
        raise UserError(f"FlowFolderDataset: {path} is not a JSON object of export settings") from None
    if isinstance(step, bool) or not isinstance(step, int) or step < 1:
        raise UserError(f"FlowFolderDataset: {path} records step {step!r}, not an int >= 1")
    return step


def _export_pairs(root: Path) -> list[_Pair]:
    pairs = []
    step = _export_step(root)
    for folder in sorted(p for p in root.iterdir() if (p / "image").is_dir()):
        images = _numbered(folder / "image", ".png")
        flows = {}
        for name, suffix in reversed(_FLOW_FOLDERS):  # earlier folders win
            flows.update(_numbered(folder / name, suffix))
        extras = {name: _numbered(folder / name, suffix) for name, suffix in _EXTRA_FOLDERS.items()}
        per_frame = {name: _numbered(folder / name, suffix) for name, (suffix, *_) in _FRAME_FOLDERS.items()}
        pairs += _pairs(folder.name, images, flows, extras, per_frame, step)
    return pairs


def _sintel_pairs(root: Path, pass_name: str) -> list[_Pair]:
    pairs = []
    for folder in sorted(p for p in (root / pass_name).iterdir() if p.is_dir()):
        images = _numbered(folder, ".png")
        pairs += _pairs(folder.name, images, _numbered(root / "flow" / folder.name, ".flo"), {}, {})
    return pairs


def _read_image(path: Path) -> torch.Tensor:
    """(3, H, W) float32 in [0, 1] from an 8- or 16-bit PNG (alpha dropped, grey repeated)."""
    array = read_png(path)
    scale = np.float32(255.0 if array.dtype == np.uint8 else 65535.0)
    planes = np.repeat(array[:, :, None], 3, axis=2) if array.ndim == 2 else array[:, :, :3]  # H×W×3
    return torch.from_numpy(np.ascontiguousarray(planes.transpose(2, 0, 1), np.float32) / scale)


def _read_channels(path: Path, names: str, folder: str) -> torch.Tensor:
    """(len(names), H, W) float32: the EXR channels `names` of `path`, or a UserError naming them."""
    channels = read_exr(path)
    if not set(names) <= set(channels):
        wanted = ", ".join(repr(c) for c in names)
        raise UserError(f"{path}: {folder} needs channels {wanted}, the file has {sorted(channels)}")
    return torch.stack([channels[c] for c in names])


def _read_linear(path: Path) -> torch.Tensor:
    """(3, H, W) float32 linear RGB from an EXR of channels R, G, B."""
    return _read_channels(path, "RGB", path.parent.name)
