"""What an export writes for each output of `torchflow.truth.render_pair`: its folder, file format and
frames, read from the one table of outputs (`torchflow.truth.outputs`).

An export takes render_pair's names (`export(..., outputs=...)`) and writes the folder of each
(`Output.folder`: KITTI's disp_0 / disp_1 for the disparities). An output whose folder is None is written
inside another output's files (`HELD_IN`: "valid" is mask == 0 of the mask files). The flow goes to one
folder per file format (`FLOW_FORMATS`).

A folder fed by an output of the pair's first frame and one of its second (image1 and image2, the right
images, their linear versions) holds one file per frame: frame k's from pair k's first-frame output, and
those of the frames that start no pair (the last `step`) from the pair that ends on them. Every other
folder holds one file per pair k, named k.

File formats: 8-bit RGB PNG for images, float32 OpenEXR R, G, B for the linear images, float32 EXR for
flow (u, v), depth (Z), points and scene flow (X, Y, Z) and face ids ("id"), KITTI 2015 PNG for the
disparities (`torchflow.io.kitti`), uint8 PNG for masks and the non-rigid map (1 non-rigid, 0 not),
uint16 PNG for object ids (+ 1, 0 sky), JSON for the object metadata. The class map goes to two folders
(`CLASS_FOLDERS`): class_id/ holds Cityscapes-style labelIds PNGs (uint8 `SemanticClass` ids) and
class_colour/ the same map in the class colours (RGB PNG, `class_palette()`), with the class table
(`class_table()`) once in DIR/classes.json.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from torchflow.arguments import check_names
from torchflow.errors import UserError
from torchflow.io import (
    write_exr,
    write_exr_depth,
    write_exr_flow,
    write_flo,
    write_kitti_disparity,
    write_kitti_flow,
    write_png,
)
from torchflow.io.atomic import write_bytes_atomic
from torchflow.scene.classes import class_palette, class_table
from torchflow.truth.outputs import OUTPUTS, TABLE, stereo_outputs

__all__ = [
    "CLASSES",
    "CLASS_FOLDERS",
    "CLASS_TABLE_JSON",
    "DEFAULT_EXPORT_OUTPUTS",
    "EXTRA_OUTPUTS",
    "FACE_ID_LIMIT",
    "FLOW_FORMATS",
    "FOLDERS",
    "HELD_IN",
    "RENAMED",
    "STEREO_EXPORTS",
    "Folder",
    "check_baseline",
    "check_outputs",
    "folders_of",
    "parse_outputs",
    "to_uint8",
]

DEFAULT_EXPORT_OUTPUTS = ("image1", "image2", "flow", "mask", "depth", "object_id")
"""What an export writes unless told otherwise: the images, the flow and its mask, depth and object ids."""
FLOW_FORMATS = {"png": "flow_viz", "flo": "flow", "kitti": "flow_kitti", "exr": "flow_exr"}
"""Flow format name (`export(formats=...)`) -> the folder of its files."""
HELD_IN = {"valid": "mask", "valid_backward": "mask_backward", "disparity_valid": "disparity_mask"}
"""An output without a folder of its own -> the output whose files hold it (as its code 0)."""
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
"""The names the export took before it took render_pair's, each added to the default outputs -> its
folder. Deprecated: a list of only these keeps that meaning for one release, with a DeprecationWarning."""
RENAMED = {"image_right": ("image_right1", "image_right2")}
"""An old export name -> the render_pair outputs it stands for (deprecated for one release)."""
STEREO_EXPORTS = frozenset(name for name in EXTRA_OUTPUTS if stereo_outputs(RENAMED.get(name, (name,))))
"""The old export names that need a stereo rig (deprecated with `EXTRA_OUTPUTS`)."""
FACE_ID_LIMIT = 2**24 - 1
"""Face ids are stored as float32 (index + 1), exact up to this."""
CLASSES = "classes.json"
"""The class table of the class_id files, in the export folder."""
CLASS_TABLE_JSON = (json.dumps(class_table(), indent=1) + "\n").encode()
CLASS_FOLDERS = ("class_id", "class_colour")
"""The folders of the class_id output: its labelIds PNGs and its colour map."""
_SPLIT = {"class_id": CLASS_FOLDERS}  # an output written to several folders (the flow's: by format)


def to_uint8(image: torch.Tensor) -> np.ndarray:
    """(3, H, W) float in [0, 1] -> (H, W, 3) uint8, rounded to nearest."""
    return image.clamp(0, 1).mul_(255).round_().to(torch.uint8).permute(1, 2, 0).contiguous().cpu().numpy()


def _write_xyz(path: Path, value: torch.Tensor) -> None:
    write_exr(path, dict(zip("XYZ", value.unbind(0), strict=True)))


def _write_linear(path: Path, image: torch.Tensor) -> None:
    write_exr(path, dict(zip("RGB", image.unbind(0), strict=True)))


def _write_face_id(path: Path, face_id: torch.Tensor) -> None:
    if int(face_id.max()) >= FACE_ID_LIMIT:
        raise UserError(
            f"outputs 'face_id': the scene has more than {FACE_ID_LIMIT} faces, more than float32 holds"
        )
    write_exr(path, {"id": (face_id + 1).to(torch.float32)})


def _write_objects(path: Path, objects: dict) -> None:
    lists = {key: value.tolist() if torch.is_tensor(value) else value for key, value in objects.items()}
    write_bytes_atomic(path, (json.dumps(lists, indent=1) + "\n").encode())


def _write_flow_colour(path: Path, flow: torch.Tensor, valid: torch.Tensor) -> None:
    from torchflow.viz import flow_to_color

    write_png(path, flow_to_color(flow, valid=valid).permute(1, 2, 0).cpu().numpy())


def _write_image(path: Path, image: torch.Tensor) -> None:
    write_png(path, to_uint8(image))


def _write_codes(path: Path, codes: torch.Tensor) -> None:
    write_png(path, codes.cpu().numpy().astype(np.uint8))


def _write_ids(path: Path, ids: torch.Tensor) -> None:
    write_png(path, ids.cpu().numpy().astype(np.uint16))


def _write_class_ids(path: Path, class_id: torch.Tensor) -> None:
    write_png(path, class_id.cpu().numpy().astype(np.uint8))


def _write_class_colour(path: Path, class_id: torch.Tensor) -> None:
    write_png(path, class_palette()[class_id.cpu()].numpy())


def _write_object_ids(path: Path, object_id: torch.Tensor) -> None:
    _write_ids(path, object_id + 1)


@dataclass(frozen=True)
class Folder:
    """One folder of an export.

    Attributes:
        name: the folder (also the file `kind` in the manifest).
        suffix: the extension of its files.
        outputs: the render_pair outputs written in it: (first frame's, second frame's) for a per-frame
            folder, else the one output (the flow's folders: "flow").
        per_frame: one file per frame (module docstring), else one per pair.
        sources: what render_pair must give for a file: the outputs, their validity and the mask that
            holds it (the flow asked with its mask is occlusion-tested: its files depend on it).
        write: writes a file from its arrays, `write(path, *arrays)`; `arrays` says which pair entries.
        arrays: the pair entries `write` takes, for a per-frame folder the first frame's (the second
            frame's are `outputs[1]`).
    """

    name: str
    suffix: str
    outputs: tuple[str, ...]
    per_frame: bool
    sources: frozenset[str]
    write: Callable
    arrays: tuple[str, ...]

    def write_file(self, path: Path, pair: dict, first: bool) -> None:
        """Write this folder's file of `pair` to `path`; `first`: of the pair's first frame."""
        arrays = self.arrays if first or not self.per_frame else self.outputs[1:]
        self.write(path, *(pair[name] for name in arrays))


_FORMATS = {  # folder -> (suffix, writer, the pair entries it writes from, beyond the folder's output)
    "flow_viz": (".png", _write_flow_colour, ("valid",)),
    "flow": (".flo", write_flo, ()),
    "flow_kitti": (".png", write_kitti_flow, ("valid",)),
    "flow_exr": (".exr", write_exr_flow, ()),
    "mask": (".png", _write_codes, ()),
    "flow_backward": (".exr", write_exr_flow, ()),
    "mask_backward": (".png", _write_codes, ()),
    "flow_all": (".exr", write_exr_flow, ()),
    "depth": (".exr", write_exr_depth, ()),
    "object_id": (".png", _write_object_ids, ()),
    "face_id": (".exr", _write_face_id, ()),
    "nonrigid": (".png", _write_codes, ()),
    "image": (".png", _write_image, ()),
    "image_linear": (".exr", _write_linear, ()),
    "depth_next": (".exr", write_exr_depth, ()),
    "points": (".exr", _write_xyz, ()),
    "scene_flow": (".exr", _write_xyz, ()),
    "scene_flow_backward": (".exr", _write_xyz, ()),
    "class_id": (".png", _write_class_ids, ()),
    "class_colour": (".png", _write_class_colour, ()),
    "objects": (".json", _write_objects, ()),
    "disp_0": (".png", write_kitti_disparity, ()),
    "disp_1": (".png", write_kitti_disparity, ()),
    "disparity_mask": (".png", _write_codes, ()),
    "image_right": (".png", _write_image, ()),
    "image_right_linear": (".exr", _write_linear, ()),
}


def _sources(outputs: Sequence[str]) -> frozenset[str]:
    """`outputs` with the validity of each and the mask that holds a validity (module docstring)."""
    wanted = set(outputs)
    for name in outputs:
        validity = OUTPUTS[name].validity
        if validity is not None:
            wanted |= {validity, HELD_IN[validity]}
    wanted |= {validity for validity, mask in HELD_IN.items() if mask in wanted}
    return frozenset(wanted)


def _folders() -> dict[str, Folder]:
    """The folders of the table's `folder` column, with the flow's in each format."""
    rows: dict[str, list] = {}
    for row in TABLE:
        if row.folder is not None:
            rows.setdefault(row.folder, []).append(row)
    folders = {}
    for folder, members in rows.items():
        outputs = tuple(row.name for row in sorted(members, key=lambda row: row.frame or 0))
        per_frame = {row.frame for row in members} == {0, 1}  # one output a frame of the pair
        for name in FLOW_FORMATS.values() if folder == "flow" else _SPLIT.get(folder, (folder,)):
            suffix, write, extra = _FORMATS[name]
            arrays = (outputs[0], *extra)
            folders[name] = Folder(name, suffix, outputs, per_frame, _sources(arrays), write, arrays)
    return {name: folders[name] for name in _FORMATS}


FOLDERS: dict[str, Folder] = _folders()
"""Folder name -> its `Folder`, in the order a pair's files are written."""


def check_outputs(outputs) -> tuple[str, ...]:
    """`outputs` (render_pair names, `OUTPUTS`) as a tuple in table order, the old names mapped.

    The old export names (`EXTRA_OUTPUTS`) stay accepted for one release with a DeprecationWarning:
    "image_right" stands for image_right1 and image_right2, and a list of only old names is read as
    before, added to `DEFAULT_EXPORT_OUTPUTS`.

    Raises:
        UserError: an empty list, a string, or an unknown name (with the nearest known one).
    """
    names = check_names(outputs, "outputs", [*OUTPUTS, *RENAMED])
    if all(name in EXTRA_OUTPUTS for name in names):
        warnings.warn(
            f"outputs {list(names)}: a list of only the export's old added outputs is read as before, "
            f"added to the default outputs {DEFAULT_EXPORT_OUTPUTS}; from the next release outputs lists "
            "every output to write: give outputs=(*DEFAULT_EXPORT_OUTPUTS, ...) to keep the default files",
            DeprecationWarning,
            stacklevel=3,
        )
        names = (*DEFAULT_EXPORT_OUTPUTS, *names)
    for old, new in RENAMED.items():
        if old in names:
            warnings.warn(f"outputs {old!r} is now {new}", DeprecationWarning, stacklevel=3)
    wanted = {new for name in names for new in RENAMED.get(name, (name,))}
    return tuple(row.name for row in TABLE if row.name in wanted)


def parse_outputs(names: Sequence[str]) -> list[str]:
    """The outputs of an export whose files are given as added to the default ones (the command line's
    `--outputs`, old names accepted): `DEFAULT_EXPORT_OUTPUTS` and `names`, for `export(outputs=...)`."""
    if isinstance(names, str):
        raise UserError(f"outputs must be a sequence of names, got the string {names!r}")
    added = [new for name in names for new in RENAMED.get(name, (name,))]
    return list(check_outputs([*DEFAULT_EXPORT_OUTPUTS, *added]))


def folders_of(outputs: Sequence[str], formats: Sequence[str]) -> list[Folder]:
    """The folders that hold `outputs` (checked names), the flow in each of `formats`, in `FOLDERS` order."""
    wanted = {OUTPUTS[HELD_IN[name]].folder if name in HELD_IN else OUTPUTS[name].folder for name in outputs}
    names = set()
    for name in wanted:
        names |= {FLOW_FORMATS[f] for f in formats} if name == "flow" else set(_SPLIT.get(name, (name,)))
    return [folder for name, folder in FOLDERS.items() if name in names]


def check_baseline(baseline, outputs: Sequence[str]) -> None:
    """`baseline`: None or a positive finite number of metres, given where a stereo output is asked for."""
    if baseline is not None and not (
        isinstance(baseline, (int, float)) and not isinstance(baseline, bool) and 0 < baseline < float("inf")
    ):
        raise UserError(f"baseline must be None (mono) or a positive number of metres, got {baseline!r}")
    stereo = stereo_outputs(outputs)
    if stereo and baseline is None:
        raise UserError(
            f"outputs {','.join(stereo)} need a stereo camera: give a baseline (metres, e.g. 0.54)"
        )
