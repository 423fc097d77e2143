"""A torch Dataset over folders of frames and ground-truth flow: `torchflow export` output and MPI Sintel.

Two layouts are read (frame numbers are the digits at the end of a file's stem):

- `torchflow export` (`torchflow.data.export`): DIR/<sequence>/image/*.png, with the flow of pair k in
  flow_exr/*.exr, flow/*.flo or flow_kitti/*.png (the first found, in that order), and mask/, depth/,
  object_id/ where present.
- MPI Sintel (Butler et al., ECCV 2012): DIR/<pass>/<sequence>/*.png (pass "clean" by default) with
  DIR/flow/<sequence>/*.flo.

Pair k is frame k and the next frame; a pair is listed when both images and a flow file of frame k exist.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from torchflow.errors import MissingFileError, UserError
from torchflow.io import read_exr_depth, read_exr_flow, read_flo, read_kitti_flow, read_png

_FLOW_FOLDERS = (("flow_exr", ".exr"), ("flow", ".flo"), ("flow_kitti", ".png"))
_NUMBER = re.compile(r"(\d+)$")


@dataclass(frozen=True)
class _Pair:
    sequence: str
    frame: int
    image1: Path
    image2: Path
    flow: Path
    mask: Path | None
    depth: Path | None
    object_id: Path | None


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
        "mask": (H, W) uint8 codes, "depth1": (H, W) float32 camera z of image1 (+inf sky),
            "object_id1": (H, W) int64 (-1 sky): only where the folder holds them.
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
        if pair.mask is not None:
            item["mask"] = torch.from_numpy(read_png(pair.mask).astype(np.uint8))
        if pair.depth is not None:
            item["depth1"] = read_exr_depth(pair.depth)
        if pair.object_id is not None:
            item["object_id1"] = torch.from_numpy(read_png(pair.object_id).astype(np.int64)) - 1
        _check_sizes(pair, {**item, "flow": flow})
        if "mask" in item:
            valid = item["mask"] == 0
        valid = torch.isfinite(flow).all(0) if valid is None else valid & torch.isfinite(flow).all(0)
        item["flow"] = torch.where(valid, flow, 0.0)  # as SyntheticDrivingDataset: 0 where not valid
        item["valid"] = valid
        item["meta"] = {"sequence": pair.sequence, "frame": pair.frame}
        return item


def _check_sizes(pair: _Pair, item: dict) -> None:
    """A UserError naming the files of `pair` and their sizes when they are not all one size."""
    sizes = {
        path: tuple(item[key].shape[-2:])
        for key, path in (
            ("image1", pair.image1), ("image2", pair.image2), ("flow", pair.flow), ("mask", pair.mask),
            ("depth1", pair.depth), ("object_id1", pair.object_id),
        )
        if key in item
    }  # fmt: skip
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


def _pairs(sequence: str, images: dict[int, Path], flows: dict[int, Path], extras: dict) -> list[_Pair]:
    return [
        _Pair(
            sequence,
            k,
            images[k],
            images[k + 1],
            flows[k],
            *(extras[name].get(k) for name in ("mask", "depth", "object_id")),
        )  # fmt: skip
        for k in sorted(images)
        if k + 1 in images and k in flows
    ]


def _export_pairs(root: Path) -> list[_Pair]:
    pairs = []
    for folder in sorted(p for p in root.iterdir() if (p / "image").is_dir()):
        images = _numbered(folder / "image", ".png")
        flows = {}
        for name, suffix in reversed(_FLOW_FOLDERS):  # earlier folders win
            flows.update(_numbered(folder / name, suffix))
        extras = {
            "mask": _numbered(folder / "mask", ".png"),
            "depth": _numbered(folder / "depth", ".exr"),
            "object_id": _numbered(folder / "object_id", ".png"),
        }
        pairs += _pairs(folder.name, images, flows, extras)
    return pairs


def _sintel_pairs(root: Path, pass_name: str) -> list[_Pair]:
    pairs = []
    extras = {"mask": {}, "depth": {}, "object_id": {}}
    for folder in sorted(p for p in (root / pass_name).iterdir() if p.is_dir()):
        images = _numbered(folder, ".png")
        pairs += _pairs(folder.name, images, _numbered(root / "flow" / folder.name, ".flo"), extras)
    return pairs


def _read_image(path: Path) -> torch.Tensor:
    """(3, H, W) float32 in [0, 1] from an 8- or 16-bit PNG (alpha dropped, grey repeated)."""
    array = read_png(path)
    scale = np.float32(255.0 if array.dtype == np.uint8 else 65535.0)
    planes = np.repeat(array[:, :, None], 3, axis=2) if array.ndim == 2 else array[:, :, :3]  # H×W×3
    return torch.from_numpy(np.ascontiguousarray(planes.transpose(2, 0, 1), np.float32) / scale)
