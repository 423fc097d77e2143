"""`torchflow preview`: a scene's frames and their flow side by side as a video (H.264 .mp4, or .gif).

Video frame k shows pair k of the preview, frames (first + k, first + k + 1) of the scene, in panels
left to right: the image of frame first + k; its forward flow in the Middlebury colours of
`torchflow.viz.flow_to_color` (black where the flow is not valid: sky, occluded, leaving the image);
and, when asked, its class map in the Cityscapes colours of `torchflow.scene.classes`. The flow's colours
use ONE scale for the whole video, the largest valid flow magnitude over all its pairs, so that a colour
means the same motion in every frame (the fastest motion of the video is the fully saturated wheel). That
scale is found by a first pass over the pairs that renders their flow alone (no images); a `max_flow`
given skips it. Frames are rendered one at a time and streamed to the encoder, so memory does not grow
with the length of the video.

An .mp4 is H.264 in yuv420p (what every player reads), whose chroma is sampled once per 2 × 2 pixels:
a frame of odd width or height gets one black column or row more. Encoding goes through imageio-ffmpeg
(the `video` extra: `pip install torchflow[video]`); the file is written under a temporary name in its
folder and renamed when complete (`torchflow.io.atomic`).

Scenes are named as `torchflow preview` takes them (`preview_scene`): a paper sequence ("S1T1",
"complex-S4T4", "S4T4+fog"), `random:SEED` or `random:SEED:INDEX` (clip INDEX of the random preset of
dataset seed SEED, default 0), or the path of a scene file.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch

from torchflow.arguments import PAPER_SIZE, check_size, is_int
from torchflow.errors import UserError
from torchflow.io.atomic import atomic_path
from torchflow.progress import progress
from torchflow.scene.classes import class_palette
from torchflow.scene.scene import Scene
from torchflow.viz import flow_to_color

__all__ = [
    "PANELS",
    "RANDOM_PAIRS",
    "VIDEO_SUFFIXES",
    "H264_CRF",
    "flow_scale",
    "image_panel",
    "class_panel",
    "preview_frames",
    "preview_scene",
    "write_preview",
    "write_video",
]

PANELS = ("image", "flow", "class")
"""The panels a preview can show, in the order given."""
VIDEO_SUFFIXES = (".mp4", ".gif")
RANDOM_PAIRS = 48
"""Pairs of a `random:` preview unless `pairs` says (two seconds at 24 fps)."""
H264_CRF = 18
"""x264's constant rate factor of an .mp4: visually lossless (0 is lossless, 51 the worst)."""
_RANDOM = re.compile(r"^random:(\d+)(?::(\d+))?$")
_INSTALL = "pip install 'torchflow[video]'"


def preview_scene(
    text: str, size: tuple[int, int] | None = None, pairs: int | None = None, ranges=None
) -> tuple[Scene, int, int]:
    """The scene that `text` names, the first frame of its preview and its number of pairs.

    Args:
        text: a paper sequence (`torchflow.scene.presets.PAPER_SEQUENCES` or a factor sequence such as
            "S4T4+fog"), "random:SEED" or "random:SEED:INDEX" (clip INDEX, default 0, of the random
            preset of dataset seed SEED: `torchflow.scene.random_scenes.random_pair`), or a scene file.
        size: (H, W) of the frames; default the paper's for the presets, the scene file's own for a file
            (its camera rescaled otherwise).
        pairs: pairs to show, an int >= 1; default every pair of the sequence or file (`RANDOM_PAIRS`
            for a random clip, whose clip is made this long).
        ranges: the `RandomRanges` of a random clip (default `RandomRanges()`).

    Returns:
        (scene, first, pairs): the preview shows the pairs (first + k, first + k + 1), k < pairs.

    Raises:
        UserError: `text` names none of these, `pairs` is more than the scene has, or `size` is bad.
        FileNotFoundError: `text` looks like a scene file's path (.toml) that does not exist.
    """
    from torchflow.scene import presets

    if pairs is not None and not (is_int(pairs) and pairs >= 1):
        raise UserError(f"pairs must be an int >= 1, got {pairs!r}")
    if size is not None:
        size = check_size(size)
    if not isinstance(text, str):
        raise UserError(f"scene must be a string naming a scene, got {text!r}")
    match = _RANDOM.match(text)
    if match:
        from torchflow.scene.random_scenes import RandomRanges, random_pair

        seed, index = int(match.group(1)), int(match.group(2) or 0)
        count = RANDOM_PAIRS if pairs is None else pairs
        ranges = RandomRanges() if ranges is None else ranges
        scene, first, _ = random_pair(seed, index, ranges, size or PAPER_SIZE, frames=count + 1)
        return scene, first, count
    if text.split("+", 1)[0] in presets.PAPER_SEQUENCES:
        scene, first = presets.paper_sequence(text, size=size or PAPER_SIZE), 0
    elif text.endswith(".toml") or os.path.isfile(text):
        from torchflow.scene.loading.scene_files import load_scene

        scene, first = load_scene(text), 0
        if size is not None and size != scene.intrinsics.size:
            scene = scene.with_intrinsics(scene.intrinsics.scaled(size))
    else:
        raise UserError(
            f"scene {text!r} is not a paper sequence (S1T1 .. S4T4, complex-S1T1 .. complex-S4T4, with "
            "+factor), random:SEED[:INDEX], nor a scene file"
        )
    available = scene.num_frames - 1 - first
    if pairs is not None and pairs > available:
        raise UserError(f"pairs {pairs}: scene {text!r} has {available} pairs")
    return scene, first, available if pairs is None else pairs


def flow_scale(scene: Scene, frames: Sequence[int], progress_bar: bool = False) -> float:
    """The largest valid forward-flow magnitude, pixels, over the pairs (f, f + 1) of `frames` (1.0 when
    no pixel is valid): the one colour scale of a preview."""
    from torchflow.truth.pair import render_sequence

    largest = 0.0
    bar = progress(len(frames), progress_bar, desc="flow scale", unit="pair")
    try:
        for _, pair in render_sequence(scene, frames, outputs=("flow", "valid")):
            flow = pair["flow"][:, pair["valid"]]
            if flow.numel():
                largest = max(largest, float(torch.linalg.vector_norm(flow.double(), dim=0).max()))
            bar.update()
    finally:
        bar.close()
    return largest if largest > 0 else 1.0


def image_panel(image: torch.Tensor) -> np.ndarray:
    """(H, W, 3) uint8 of a (3, H, W) float image in [0, 1] (clamped, rounded)."""
    return (image.clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).cpu().numpy()


def class_panel(class_id: torch.Tensor) -> np.ndarray:
    """(H, W, 3) uint8 Cityscapes colours of an (H, W) class map (`torchflow.scene.classes`)."""
    palette = class_palette()
    return palette.index_select(0, class_id.cpu().reshape(-1)).view(*class_id.shape, 3).numpy()


def preview_frames(
    scene: Scene, frames: Sequence[int], max_flow: float, panels: Sequence[str] = ("image", "flow")
) -> Iterator[np.ndarray]:
    """The video frames of pairs (f, f + 1) of `frames`: (H, W', 3) uint8, the `panels` side by side
    (W' = len(panels) · W), the flow coloured at the scale `max_flow` (pixels)."""
    from torchflow.truth.pair import render_sequence

    outputs = ["flow", "valid"]
    if "image" in panels:
        outputs.append("image1")
    if "class" in panels:
        outputs.append("class_id")
    for _, pair in render_sequence(scene, frames, outputs=tuple(outputs)):
        drawn = {}
        if "image" in panels:
            drawn["image"] = image_panel(pair["image1"])
        if "flow" in panels:
            colours = flow_to_color(pair["flow"], max_flow=max_flow, valid=pair["valid"])
            drawn["flow"] = colours.permute(1, 2, 0).cpu().numpy()
        if "class" in panels:
            drawn["class"] = class_panel(pair["class_id"])
        yield np.concatenate([drawn[name] for name in panels], axis=1)


def _check_path(path) -> Path:
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise UserError(f"path {path}: a preview is an .mp4 (H.264) or a .gif, got {path.suffix or 'none'}")
    if not path.parent.is_dir():
        raise UserError(f"path {path}: its folder {path.parent} does not exist")
    return path


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_fps(fps) -> float:
    if not (_is_number(fps) and math.isfinite(fps) and fps > 0):
        raise UserError(f"fps must be a positive number, got {fps!r}")
    return float(fps)


def _ffmpeg():
    try:
        import imageio_ffmpeg
    except ImportError:
        raise UserError(f"writing a video needs imageio-ffmpeg: {_INSTALL}") from None
    return imageio_ffmpeg


def write_video(path, frames: Iterator[np.ndarray], fps: float, count: int | None = None,
                progress_bar: bool = False) -> tuple[int, int, int]:  # fmt: skip
    """Encode (H, W, 3) uint8 frames, all of one size, to `path` (.mp4: H.264 yuv420p at `H264_CRF`;
    .gif: a palette made from all its frames), atomically; a frame of odd size gets one black
    column or row more. Returns (frames written, height, width) of the file."""
    path = _check_path(path)
    ffmpeg = _ffmpeg()
    fps = _check_fps(fps)
    gif = path.suffix.lower() == ".gif"
    if gif:
        codec, pix_fmt, params = "gif", "pal8", ["-vf", "split[a][b];[a]palettegen[p];[b][p]paletteuse",
                                                 "-loop", "0", "-f", "gif"]  # fmt: skip
    else:
        codec, pix_fmt, params = "libx264", "yuv420p", ["-crf", str(H264_CRF), "-f", "mp4"]
    written, size, writer = 0, None, None
    bar = progress(count or 0, progress_bar, desc="preview", unit="frame")
    try:
        with atomic_path(path) as tmp:
            try:
                for frame in frames:
                    if size is None:
                        size = frame.shape[:2]
                        padded = (size[0] + size[0] % 2, size[1] + size[1] % 2)
                        writer = ffmpeg.write_frames(
                            str(tmp), (padded[1], padded[0]), fps=float(fps), codec=codec,
                            pix_fmt_out=pix_fmt, quality=None, macro_block_size=1, output_params=params,
                            ffmpeg_log_level="error",
                        )  # fmt: skip
                        writer.send(None)
                    elif frame.shape[:2] != size:
                        raise UserError(
                            f"frames must all be {size}, got {frame.shape[:2]} at frame {written}"
                        )
                    canvas = np.zeros((*padded, 3), np.uint8)
                    canvas[: size[0], : size[1]] = frame
                    writer.send(canvas)
                    written += 1
                    bar.update()
                if writer is None:
                    raise UserError("frames is empty: a video needs at least one frame")
            finally:
                if writer is not None:
                    writer.close()  # ffmpeg finishes the file (removed on an error)
    finally:
        bar.close()
    return written, *padded


def write_preview(
    scene: Scene,
    path,
    *,
    first: int = 0,
    pairs: int | None = None,
    fps: float | None = None,
    panels: Sequence[str] = ("image", "flow"),
    max_flow: float | None = None,
    progress_bar: bool = False,
) -> dict:
    """Write the preview video of `scene` (module docstring) to `path`.

    Args:
        scene: the scene.
        path: the video file, ending in .mp4 or .gif; its folder must exist.
        first: the first frame of the first pair.
        pairs: pairs shown (video frames), default every pair from `first` on.
        fps: frames per second of the video, default the scene's.
        panels: names from `PANELS`, left to right.
        max_flow: the flow magnitude (pixels) of full colour saturation; default the largest valid one
            of the video's pairs (a first pass renders their flow).
        progress_bar: progress bars on stderr.

    Returns:
        {"path", "frames", "height", "width" (of the video), "fps", "max_flow", "panels"}.

    Example:
        >>> write_preview(paper_sequence("S1T1", size=(120, 160)), "s1t1.mp4")  # doctest: +SKIP
    """
    from torchflow.arguments import check_names

    path = _check_path(path)
    _ffmpeg()  # before any rendering
    panels = check_names(list(panels), "panels", PANELS)
    if len(set(panels)) != len(panels):
        raise UserError(f"panels must be distinct, got {list(panels)}")
    if not (is_int(first) and 0 <= first < scene.num_frames - 1):
        raise UserError(f"first must be a frame in [0, {scene.num_frames - 2}], got {first!r}")
    available = scene.num_frames - 1 - first
    pairs = available if pairs is None else pairs
    if not (is_int(pairs) and 1 <= pairs <= available):
        raise UserError(f"pairs must be an int in [1, {available}], got {pairs!r}")
    if max_flow is not None and not (_is_number(max_flow) and 0 < max_flow < math.inf):
        raise UserError(f"max_flow must be a positive number of pixels, got {max_flow!r}")
    fps = _check_fps(scene.fps if fps is None else fps)
    frames = range(first, first + pairs)
    if max_flow is not None or "flow" not in panels:
        scale = 1.0 if max_flow is None else float(max_flow)
    else:
        scale = flow_scale(scene, frames, progress_bar)
    video = preview_frames(scene, frames, scale, panels)
    count, height, width = write_video(path, video, fps, count=pairs, progress_bar=progress_bar)
    return {"path": str(path), "frames": count, "height": height, "width": width, "fps": float(fps),
            "max_flow": scale, "panels": list(panels)}  # fmt: skip
