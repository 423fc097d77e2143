"""`torchflow sheet`: the layout of the contact sheet, each tile holding its sample's image, flow colours
and class map exactly (read back from the PNG), the class count, its labels, the same bytes when rerun,
and its errors."""

import numpy as np
import pytest
import torch

from torchflow.errors import UserError
from torchflow.io import read_png
from torchflow.scene.classes import CLASS_COLOURS, SemanticClass
from torchflow.scene.random_content import full_ranges
from torchflow.scene.random_scenes import RandomRanges, random_pair
from torchflow.tools.cli import main
from torchflow.tools.sheet import BACKGROUND, draw_text, sheet_layout, write_sheet
from torchflow.truth.pair import render_pair
from torchflow.viz import flow_to_color

SIZE = (24, 32)
SAMPLES = 3
RANGES = RandomRanges.classic(texture=(4, 4), building_seed=(3, 3))  # one texture level, one street: quick


def _reference(seed, index, ranges):
    """The sample's three panels and class ids, made here from render_pair."""
    scene, frame, _ = random_pair(seed, index, ranges, SIZE)
    pair = render_pair(scene, frame, outputs=("image1", "flow", "valid", "class_id"))
    image = (pair["image1"].clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
    flow = flow_to_color(pair["flow"], valid=pair["valid"]).permute(1, 2, 0).numpy()
    classes = pair["class_id"].numpy()
    colours = np.zeros((*classes.shape, 3), np.uint8)
    for cls, rgb in CLASS_COLOURS.items():
        colours[classes == int(cls)] = rgb
    return (image, flow, colours), set(np.unique(classes).tolist())


@pytest.fixture(scope="module")
def references():
    return [_reference(5, index, RANGES) for index in range(SAMPLES)]


@pytest.fixture(scope="module")
def sheet(tmp_path_factory):
    path = tmp_path_factory.mktemp("sheet") / "sheet.png"
    result = write_sheet(path, SAMPLES, seed=5, ranges=RANGES, size=SIZE, columns=2)
    return path, result


class TestLayout:
    def test_geometry(self):
        # cells: label 14 + H high, 3 W + 2·2 wide; 6 px apart and from the edges; 2 to a row
        shape, corners = sheet_layout(3, (10, 20), 2)
        assert shape == (6 + 2 * (24 + 6), 6 + 2 * (64 + 6))
        assert [label for label, _ in corners] == [(6, 6), (6, 76), (36, 6)]
        assert corners[1][1] == [(20, 76), (20, 98), (20, 120)]
        assert sheet_layout(1, (10, 20), 4)[0] == (36, 76)  # a short row is no wider than its cells

    def test_tiles_hold_each_samples_panels(self, sheet, references):
        path, result = sheet
        image = read_png(path)
        shape, corners = sheet_layout(SAMPLES, SIZE, 2)
        assert image.shape == (*shape, 3) and tuple(result["shape"]) == shape
        covered = np.zeros(shape, bool)
        for index, (_, origins) in enumerate(corners):
            panels, _ = references[index]
            for panel, (y, x) in zip(panels, origins, strict=True):
                assert np.array_equal(image[y : y + SIZE[0], x : x + SIZE[1]], panel), (index, y, x)
                covered[y : y + SIZE[0], x : x + SIZE[1]] = True
        for label, _ in corners:  # the label strips hold text on the background
            strip = image[label[0] : label[0] + 14, label[1] : label[1] + 3 * SIZE[1] + 4]
            assert set(np.unique(strip).tolist()) == {BACKGROUND, 235}
            covered[label[0] : label[0] + 14, label[1] : label[1] + 3 * SIZE[1] + 4] = True
        assert (image[~covered] == BACKGROUND).all()

    def test_rerun_gives_the_same_bytes(self, tmp_path):
        first, again = tmp_path / "first.png", tmp_path / "again.png"
        for path in (first, again):
            write_sheet(path, 1, seed=5, ranges=RANGES, size=SIZE)
        assert again.read_bytes() == first.read_bytes()


class TestClasses:
    def test_count_over_the_samples(self, sheet, references):
        _, result = sheet
        seen, counts = set(), []
        for _, classes in references:
            seen |= classes
            counts.append(len(classes))
        assert result["classes"] == [SemanticClass(c).name.lower() for c in sorted(seen)]
        assert result["per_sample"] == counts

    def test_cli_prints_the_count(self, tmp_path, capsys):
        path = tmp_path / "full.png"
        assert main(["sheet", "--out", str(path), "--samples", "1", "--size", "32x24", "--ranges", "full",
                     "--no-progress"]) == 0  # fmt: skip
        seen = _reference(0, 0, full_ranges())[1]
        printed = capsys.readouterr().out
        assert f"1 sample of the random preset (seed 0, ranges full): {len(seen)} distinct classes" in printed
        assert read_png(path).shape == (*sheet_layout(1, SIZE, 2)[0], 3)


def test_draw_text_dots():
    canvas = np.zeros((12, 12, 3), np.uint8)
    draw_text(canvas, "1", 1, 1)
    dots = np.array([[0, 1, 0], [1, 1, 0], [0, 1, 0], [0, 1, 0], [1, 1, 1]], bool).repeat(2, 0).repeat(2, 1)
    expected = np.zeros((12, 12), bool)
    expected[1:11, 1:7] = dots
    assert np.array_equal(canvas[..., 0] > 0, expected) and (canvas[expected] == 235).all()


def test_errors(tmp_path, capsys):
    with pytest.raises(UserError, match=r"path .*x\.jpg: a contact sheet is a \.png"):
        write_sheet(tmp_path / "x.jpg")
    with pytest.raises(UserError, match="samples must be an int >= 1, got 0"):
        write_sheet(tmp_path / "x.png", 0)
    assert main(["sheet", "--out", str(tmp_path / "x.jpg")]) == 2
    assert "--out" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
