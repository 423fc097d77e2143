"""The one table of outputs: every name `render_pair` makes, what it is, its shape and dtype, which frame
it belongs to, what it needs, and where an export writes it.

`torchflow.truth.render_pair`, `torchflow.data.SyntheticDrivingDataset`, `torchflow.data.export` and the
documentation all read this table, so an output has one name everywhere. A dataset sample key is the
output's name; a clip stacks each output along a new first dimension under the same name, except the
images: "image1" and "image2" of a clip's pairs are one "images" stack of every frame (`CLIP_KEYS`).

Shapes: H, W the image size; O the scene's objects. dtype "float" is the request's `dtype` (float32 or
float64); the images are float32 whatever it is.
"""

from __future__ import annotations

from dataclasses import dataclass

from torchflow.arguments import check_names
from torchflow.errors import UserError

__all__ = [
    "CLIP_KEYS",
    "IMAGE_OUTPUTS",
    "MOTION_3D_OUTPUTS",
    "OUTPUTS",
    "STEREO_OUTPUTS",
    "TABLE",
    "Output",
    "check_outputs",
    "stereo_outputs",
]


@dataclass(frozen=True)
class Output:
    """One output of `render_pair`.

    Attributes:
        name: its name in `render_pair`, the dataset, the export and the docs.
        description: what it is, in a line.
        shape: e.g. "(2, H, W)"; "dict" for the object metadata.
        dtype: "float" (the request's dtype), "float32", "float64", "uint8", "bool" or "int64".
        frame: 0 if it is of the pair's first frame, 1 of its second, None if it is of the pair itself.
        needs: what it needs beyond one camera's raster of frame t: "stereo" (a stereo rig),
            "right view" (a raster of the right camera), "occlusion" (a raster of the other frame and the
            occlusion test), "images" (texturing and shading).
        group: "flow", "frame" (per-frame ground truth), "image", "3d" (3D motion, classes, objects) or
            "stereo".
        validity: the bool output that is True exactly where this one is defined (the dataset zeroes
            it elsewhere and renders the validity with it), or None.
        folder: the folder of its files in an export (KITTI's disp_0 / disp_1 where KITTI users expect
            them), or None where the export writes it inside another output's files.
    """

    name: str
    description: str
    shape: str
    dtype: str
    frame: int | None
    needs: frozenset[str]
    group: str
    validity: str | None = None
    folder: str | None = None


def _row(name, description, shape, dtype, frame, needs, group, validity=None, folder=None) -> Output:
    return Output(name, description, shape, dtype, frame, frozenset(needs), group, validity, folder)


_OCC = ("occlusion",)
TABLE: tuple[Output, ...] = (
    _row("flow", "forward flow, frame t to t + step, pixels (u right, v down); NaN where mask != 0",
         "(2, H, W)", "float", None, _OCC, "flow", "valid", "flow"),
    _row("mask", "codes of the forward flow: 0 valid, 1 sky, 2 leaves the image, 3 occluded, 4 behind",
         "(H, W)", "uint8", None, _OCC, "flow", None, "mask"),
    _row("valid", "mask == 0", "(H, W)", "bool", None, _OCC, "flow"),
    _row("flow_all", "forward flow with the true motion of hidden and leaving points too (mask 0, 2, 3); "
         "NaN on sky and behind the camera", "(2, H, W)", "float", None, (), "flow", None, "flow_all"),
    _row("flow_backward", "backward flow, frame t + step to t, on the grid of t + step",
         "(2, H, W)", "float", None, _OCC, "flow", "valid_backward", "flow_backward"),
    _row("mask_backward", "codes of the backward flow", "(H, W)", "uint8", None, _OCC, "flow", None,
         "mask_backward"),
    _row("valid_backward", "mask_backward == 0", "(H, W)", "bool", None, _OCC, "flow"),
    _row("depth", "camera z of frame t (+inf on sky)", "(H, W)", "float", 0, (), "frame", None, "depth"),
    _row("object_id", "object id of frame t (-1 sky)", "(H, W)", "int64", 0, (), "frame", None,
         "object_id"),
    _row("face_id", "face index of frame t (-1 sky)", "(H, W)", "int64", 0, (), "frame", None, "face_id"),
    _row("nonrigid", "True where the visible surface of frame t deforms (not rigidly moving)", "(H, W)",
         "bool", 0, (), "frame", None, "nonrigid"),
    _row("image1", "RGB of frame t in [0, 1]", "(3, H, W)", "float32", 0, ("images",), "image", None,
         "image"),
    _row("image2", "RGB of frame t + step in [0, 1]", "(3, H, W)", "float32", 1, ("images",), "image", None,
         "image"),
    _row("image1_linear", "image1 before the tone curve and the clamp (linear light)", "(3, H, W)",
         "float32", 0, ("images",), "image", None, "image_linear"),
    _row("image2_linear", "image2 before the tone curve and the clamp", "(3, H, W)", "float32", 1,
         ("images",), "image", None, "image_linear"),
    _row("depth_next", "camera z of frame t + step on its own grid (+inf on sky)", "(H, W)", "float", 1, (),
         "3d", None, "depth_next"),
    _row("points", "camera point X of frame t, metres (NaN sky)", "(3, H, W)", "float", 0, (), "3d", None,
         "points"),
    _row("scene_flow", "X' - X from frame t to t + step, metres (NaN where mask != 0)", "(3, H, W)",
         "float", None, _OCC, "3d", "valid", "scene_flow"),
    _row("scene_flow_backward", "the same from t + step to t (NaN where mask_backward != 0)", "(3, H, W)",
         "float", None, _OCC, "3d", "valid_backward", "scene_flow_backward"),
    _row("class_id", "Cityscapes labelId of frame t", "(H, W)", "int64", 0, (), "3d", None, "class_id"),
    _row("objects", "each object's id, name, class, poses at t and t + step, and box", "dict", "dict", None,
         (), "3d", None, "objects"),
    _row("disparity", "fx B / z at frame t, pixels (NaN sky)", "(H, W)", "float", 0, ("stereo",), "stereo",
         None, "disp_0"),
    _row("disparity_next", "fx B / z' of the same point at t + step, on the grid of t (KITTI disp_1)",
         "(H, W)", "float", None, ("stereo",), "stereo", None, "disp_1"),
    _row("disparity_mask", "codes of frame t's points in the right camera (0 valid)", "(H, W)", "uint8", 0,
         ("stereo", "right view"), "stereo", None, "disparity_mask"),
    _row("disparity_valid", "disparity_mask == 0", "(H, W)", "bool", 0, ("stereo", "right view"), "stereo"),
    _row("image_right1", "RGB of the right camera at frame t", "(3, H, W)", "float32", 0,
         ("stereo", "right view", "images"), "stereo", None, "image_right"),
    _row("image_right2", "RGB of the right camera at frame t + step", "(3, H, W)", "float32", 1,
         ("stereo", "right view", "images"), "stereo", None, "image_right"),
    _row("image_right1_linear", "image_right1 in linear light", "(3, H, W)", "float32", 0,
         ("stereo", "right view", "images"), "stereo", None, "image_right_linear"),
    _row("image_right2_linear", "image_right2 in linear light", "(3, H, W)", "float32", 1,
         ("stereo", "right view", "images"), "stereo", None, "image_right_linear"),
)  # fmt: skip
"""Every output, in the order the docs list them."""

OUTPUTS: dict[str, Output] = {row.name: row for row in TABLE}
"""name -> its `Output` row."""
STEREO_OUTPUTS = frozenset(row.name for row in TABLE if "stereo" in row.needs)
"""The outputs that need the right camera of a stereo rig."""
IMAGE_OUTPUTS = frozenset(row.name for row in TABLE if "images" in row.needs)
"""The outputs that texture and shade."""
MOTION_3D_OUTPUTS = frozenset(row.name for row in TABLE if row.group == "3d")
"""3D motion, classes and object metadata: outputs of one camera beyond the flow and its masks."""
CLIP_KEYS = {"image1": "images", "image2": "images"}
"""A clip's sample key where it is not the output's name: the pair images are one stack of frames."""


def stereo_outputs(names) -> list[str]:
    """The names among `names` that need a stereo rig, in table order (for the one message saying so)."""
    wanted = set(names)
    return [row.name for row in TABLE if row.name in wanted and "stereo" in row.needs]


def check_outputs(
    names, baseline: float | None, name: str = "outputs", *, scene: str | None = None
) -> frozenset:
    """`names` checked against the table: a non-empty sequence of output names (did-you-mean for a near
    miss, `torchflow.arguments.check_names`), whose stereo outputs have a stereo rig to come from.

    Args:
        names: the requested output names.
        baseline: the stereo baseline of the scenes they are asked of (`CameraRig.baseline`, metres), None
            for a mono rig.
        name: the argument's name in the caller's messages.
        scene: the scene's name, for the message (None: no name to give).

    Returns:
        The names as a frozenset.

    Raises:
        UserError: `names` is empty, a string, holds a name not in the table, or asks for stereo outputs
            of a mono rig.
    """
    names = frozenset(check_names(names, name, OUTPUTS))
    stereo = stereo_outputs(names)
    if stereo and baseline is None:
        of = f"scene {scene!r} is" if scene is not None else "the scenes are"
        raise UserError(
            f"{name} {stereo} need a stereo camera, but {of} mono (a CameraRig.baseline of None; e.g. "
            "presets.paper_sequence(name, baseline=0.54))"
        )
    return names
