"""`torchflow sheet`: a contact sheet of random samples, each its image, flow colours and class map.

Sample i is pair i of the random preset (`torchflow.scene.random_scenes.random_pair(seed, i, ranges,
size)`, the pair `SyntheticDrivingDataset(preset="random", seed=seed, ranges=ranges)[i]` renders),
rendered at the default image quality. Its cell holds a label strip ("i: N classes": the sample's index
and the number of classes its class map shows) above three panels left to right: the image of the
pair's first frame, its forward flow in the Middlebury colours of `torchflow.viz.flow_to_color` (each
sample at its own scale, its largest valid magnitude; black where the flow is not valid) and its class
map in the Cityscapes colours of `torchflow.scene.classes`. Cells run left to right, then down,
`columns` to a row. The sheet is a PNG written by `torchflow.io.write_png`: the same arguments give
the same bytes.

The geometry, pixels: panels of the sample size (H, W), `PANEL_GAP` apart; a cell is `LABEL_HEIGHT` +
H high and 3 W + 2 `PANEL_GAP` wide; cells are `CELL_GAP` apart and from the sheet's edges
(`sheet_layout`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from torchflow.arguments import check_seed, check_size, is_int
from torchflow.errors import UserError
from torchflow.progress import progress
from torchflow.scene.classes import SemanticClass
from torchflow.tools.preview import class_panel, image_panel
from torchflow.viz import flow_to_color

__all__ = [
    "BACKGROUND",
    "CELL_GAP",
    "LABEL_HEIGHT",
    "PANEL_GAP",
    "SHEET_PANELS",
    "class_summary",
    "draw_text",
    "render_sample",
    "sheet_layout",
    "write_sheet",
]

SHEET_PANELS = ("image", "flow", "class")
LABEL_HEIGHT = 14
PANEL_GAP = 2
CELL_GAP = 6
BACKGROUND = 32  # grey level of the sheet between panels
_TEXT = 235  # grey level of the labels
_SCALE = 2  # pixels per font dot
# 3 × 5 dot glyphs, rows top to bottom, "1" a dot
_GLYPHS = {
    "0": ("111", "101", "101", "101", "111"), "1": ("010", "110", "010", "010", "111"),
    "2": ("111", "001", "111", "100", "111"), "3": ("111", "001", "111", "001", "111"),
    "4": ("101", "101", "111", "001", "001"), "5": ("111", "100", "111", "001", "111"),
    "6": ("111", "100", "111", "101", "111"), "7": ("111", "001", "010", "010", "010"),
    "8": ("111", "101", "111", "101", "111"), "9": ("111", "101", "111", "001", "111"),
    ":": ("000", "010", "000", "010", "000"), " ": ("000",) * 5,
    "a": ("000", "011", "101", "101", "011"), "c": ("000", "011", "100", "100", "011"),
    "e": ("000", "111", "111", "100", "011"), "l": ("100", "100", "100", "100", "011"),
    "s": ("000", "011", "110", "001", "110"),
}  # fmt: skip


def draw_text(canvas: np.ndarray, text: str, y: int, x: int) -> None:
    """Draw `text` (digits, ":", space and the letters of "classes") into the (H, W, 3) uint8 `canvas`
    with its top-left corner at (y, x): 3 × 5 dot glyphs, each dot `_SCALE` pixels, one dot apart."""
    for k, char in enumerate(text):
        glyph = np.array([[c == "1" for c in row] for row in _GLYPHS[char]])
        dots = glyph.repeat(_SCALE, 0).repeat(_SCALE, 1)
        left = x + k * 4 * _SCALE
        region = canvas[y : y + dots.shape[0], left : left + dots.shape[1]]
        region[dots[: region.shape[0], : region.shape[1]]] = _TEXT


def sheet_layout(samples: int, size: tuple[int, int], columns: int) -> tuple[tuple[int, int], list]:
    """The sheet's (height, width) and, per sample, the (y, x) top-left corners of its label strip and of
    its panels (`SHEET_PANELS` order), for `samples` samples of `size` (H, W), `columns` to a row.

    Example:
        >>> sheet_layout(1, (10, 20), 1)
        ((36, 76), [((6, 6), [(20, 6), (20, 28), (20, 50)])])
    """
    height, width = size
    cell = (LABEL_HEIGHT + height, 3 * width + 2 * PANEL_GAP)
    rows = -(-samples // columns)
    shape = (CELL_GAP + rows * (cell[0] + CELL_GAP), CELL_GAP + min(columns, samples) * (cell[1] + CELL_GAP))
    corners = []
    for i in range(samples):
        y = CELL_GAP + (i // columns) * (cell[0] + CELL_GAP)
        x = CELL_GAP + (i % columns) * (cell[1] + CELL_GAP)
        panels = [(y + LABEL_HEIGHT, x + p * (width + PANEL_GAP)) for p in range(3)]
        corners.append(((y, x), panels))
    return shape, corners


def render_sample(seed: int, index: int, ranges, size: tuple[int, int]) -> tuple[list[np.ndarray], set]:
    """The three (H, W, 3) uint8 panels of sample `index` (module docstring) and the set of class ids
    its class map shows."""
    from torchflow.scene.random_scenes import random_pair
    from torchflow.truth.pair import render_pair

    scene, frame, _ = random_pair(seed, index, ranges, size)
    pair = render_pair(scene, frame, outputs=("image1", "flow", "valid", "class_id"))
    flow = flow_to_color(pair["flow"], valid=pair["valid"]).permute(1, 2, 0).numpy()
    panels = [image_panel(pair["image1"]), flow, class_panel(pair["class_id"])]
    return panels, set(torch.unique(pair["class_id"]).tolist())


def write_sheet(
    path,
    samples: int = 16,
    *,
    seed: int = 0,
    ranges=None,
    size: tuple[int, int] = (120, 160),
    columns: int = 2,
    progress_bar: bool = False,
) -> dict:
    """Render `samples` random samples (module docstring) and write their contact sheet to `path`.

    Args:
        path: the PNG file; its folder must exist.
        samples: the samples 0 .. samples - 1, an int >= 1.
        seed: the dataset seed of the random preset.
        ranges: its `RandomRanges` (default `RandomRanges()`).
        size: (H, W) of each panel, the size the samples render at.
        columns: samples to a row, an int >= 1.
        progress_bar: a progress bar on stderr.

    Returns:
        {"path", "samples", "classes": the distinct class names over all samples in id order,
        "per_sample": the number of classes each sample shows, "shape": the sheet's (H, W)}.
    """
    from torchflow.io import write_png
    from torchflow.scene.random_scenes import RandomRanges

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise UserError(f"path {path}: a contact sheet is a .png, got {path.suffix or 'none'}")
    if not path.parent.is_dir():
        raise UserError(f"path {path}: its folder {path.parent} does not exist")
    for name, value in (("samples", samples), ("columns", columns)):
        if not (is_int(value) and value >= 1):
            raise UserError(f"{name} must be an int >= 1, got {value!r}")
    seed, size = check_seed(seed), check_size(size, minimum=8)
    ranges = RandomRanges() if ranges is None else ranges
    shape, corners = sheet_layout(samples, size, columns)
    canvas = np.full((*shape, 3), BACKGROUND, np.uint8)
    seen, per_sample = set(), []
    bar = progress(samples, progress_bar, desc="sheet", unit="sample")
    try:
        for index, (label, origins) in enumerate(corners):
            panels, classes = render_sample(seed, index, ranges, size)
            for panel, (y, x) in zip(panels, origins, strict=True):
                canvas[y : y + size[0], x : x + size[1]] = panel
            seen |= classes
            per_sample.append(len(classes))
            draw_text(canvas, f"{index}: {len(classes)} classes", label[0] + 2, label[1] + 1)
            bar.update()
    finally:
        bar.close()
    write_png(path, canvas)
    names = [SemanticClass(c).name.lower() for c in sorted(seen)]
    return {"path": str(path), "samples": samples, "classes": names, "per_sample": per_sample,
            "shape": shape}  # fmt: skip


def class_summary(result: dict, seed: int, ranges_name: str) -> str:
    """The line `torchflow sheet` prints: how many distinct classes the samples show, and which."""
    classes: Sequence[str] = result["classes"]
    samples = f"{result['samples']} sample{'s' if result['samples'] != 1 else ''}"
    return (
        f"{samples} of the random preset (seed {seed}, ranges {ranges_name}): {len(classes)} distinct "
        f"classes: {', '.join(classes)}; sheet {result['path']} ({result['shape'][1]}x{result['shape'][0]})"
    )
