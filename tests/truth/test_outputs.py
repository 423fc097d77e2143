"""The one table of outputs: the docs show it, and `render_pair` returns what it says."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

import torchflow.truth.frames as frames_module
import torchflow.view as view_module
from torchflow.errors import UserError
from torchflow.scene.presets import KITTI_BASELINE, paper_sequence
from torchflow.truth import IMAGE_OUTPUTS, MOTION_3D_OUTPUTS, OUTPUTS, STEREO_OUTPUTS, TABLE, render_pair
from torchflow.truth.outputs import check_outputs, stereo_outputs

DOC = Path(__file__).resolve().parents[2] / "docs" / "ground-truth.md"
MARKER = "<!-- generated from torchflow.truth.outputs.TABLE"
FRAMES = {0: "t", 1: "t + step", None: "pair"}
# frame t + step outputs and their twin of frame t: the second frame of pair k is the first of pair k + 1
NEXT_FRAME_TWINS = {
    "image2": "image1",
    "image2_linear": "image1_linear",
    "image_right2": "image_right1",
    "image_right2_linear": "image_right1_linear",
    "depth_next": "depth",
}


def markdown_table() -> list[str]:
    """The docs' table of outputs, one line a row, as the table gives it."""
    lines = [
        "| output | shape | dtype | frame | needs | export folder | meaning |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in TABLE:
        needs = ", ".join(sorted(row.needs)) or "—"
        folder = f"`{row.folder}`" if row.folder else "—"
        lines.append(
            f"| `{row.name}` | {row.shape} | {row.dtype} | {FRAMES[row.frame]} | {needs} | {folder} | "
            f"{row.description} |"
        )
    return lines


def documented_table() -> list[str]:
    """The table that follows the marker in docs/ground-truth.md."""
    lines = DOC.read_text().splitlines()
    start = next(k for k, line in enumerate(lines) if line.startswith(MARKER)) + 1
    end = next(k for k in range(start, len(lines)) if not lines[k].startswith("|"))
    return lines[start:end]


def test_the_docs_show_the_table():
    expected = "\n".join(markdown_table())
    assert documented_table() == markdown_table(), f"docs/ground-truth.md's table should read:\n{expected}"


def test_the_sets_are_the_tables_rows():
    assert list(OUTPUTS) == [row.name for row in TABLE] and len(set(OUTPUTS)) == len(TABLE)
    assert STEREO_OUTPUTS == {name for name, row in OUTPUTS.items() if "stereo" in row.needs}
    assert IMAGE_OUTPUTS == {name for name, row in OUTPUTS.items() if "images" in row.needs}
    assert MOTION_3D_OUTPUTS == {name for name, row in OUTPUTS.items() if row.group == "3d"}
    # every output that views the right camera needs the rig, and every image output is of one frame
    assert all("stereo" in row.needs for row in TABLE if "right view" in row.needs)
    assert all(row.frame in (0, 1) for row in TABLE if row.name in IMAGE_OUTPUTS)
    assert {row.validity for row in TABLE} - {None} <= set(OUTPUTS)
    assert stereo_outputs(["image_right2", "flow", "disparity"]) == ["disparity", "image_right2"]


def expected_shape(row, height: int, width: int) -> tuple[int, ...]:
    sizes = {"H": height, "W": width}
    return tuple(int(part) if part.isdigit() else sizes[part] for part in re.findall(r"\w+", row.shape))


@pytest.fixture(scope="module")
def scene():
    return paper_sequence("complex-S4T4", size=(24, 32), baseline=KITTI_BASELINE)


@pytest.fixture(scope="module")
def pairs(scene):
    """Every output of pairs 0 and 1, in float64 (so that "float" and "float32" differ)."""
    return [render_pair(scene, k, outputs=tuple(OUTPUTS), dtype=torch.float64, supersample=1) for k in (0, 1)]


class TestRenderPairGivesTheTable:
    @pytest.mark.parametrize("name", list(OUTPUTS))
    def test_shape_and_dtype(self, pairs, name):
        row, value = OUTPUTS[name], pairs[0][name]
        if row.shape == "dict":
            assert isinstance(value, dict) and row.dtype == "dict"
            return
        assert tuple(value.shape) == expected_shape(row, 24, 32)
        assert value.dtype == (torch.float64 if row.dtype == "float" else getattr(torch, row.dtype))

    def test_float32_request(self, scene):
        names = [name for name, row in OUTPUTS.items() if row.dtype == "float"]
        pair = render_pair(scene, 0, outputs=names, supersample=1)
        assert {pair[name].dtype for name in names} == {torch.float32}

    def test_each_output_alone(self, scene, pairs):
        for name in OUTPUTS:
            alone = render_pair(scene, 0, outputs=(name,), dtype=torch.float64, supersample=1)
            assert set(alone) == {name, "intrinsics", "world_T_camera"}

    def test_validity(self, pairs):
        for row in TABLE:
            if row.validity is not None:
                defined = ~torch.isnan(pairs[0][row.name]).any(0)
                assert torch.equal(defined, pairs[0][row.validity]), row.name

    def test_second_frame_outputs_are_of_frame_t_plus_step(self, pairs):
        assert set(NEXT_FRAME_TWINS) == {row.name for row in TABLE if row.frame == 1}
        for name, twin in NEXT_FRAME_TWINS.items():
            assert OUTPUTS[twin].frame == 0
            assert torch.equal(pairs[0][name], pairs[1][twin]), name

    def test_images_shade_only_for_image_outputs(self, scene, monkeypatch):
        calls = []
        real = frames_module.render_image
        monkeypatch.setattr(frames_module, "render_image", lambda *a, **k: calls.append(1) or real(*a, **k))
        render_pair(scene, 0, outputs=tuple(set(OUTPUTS) - IMAGE_OUTPUTS), supersample=1)
        assert calls == []
        for name in IMAGE_OUTPUTS:
            render_pair(scene, 0, outputs=(name,), supersample=1)
            assert len(calls) == 1, name
            calls.clear()

    def test_right_view_only_for_its_outputs(self, scene, monkeypatch):
        cameras = []
        real = view_module.FrameView.of
        monkeypatch.setattr(
            view_module.FrameView,
            "of",
            lambda *a, **k: cameras.append(k.get("camera", "left")) or real(*a, **k),
        )
        for row in TABLE:
            cameras.clear()
            render_pair(scene, 0, outputs=(row.name,), supersample=1)
            assert ("right" in cameras) == ("right view" in row.needs), row.name


class TestCheckOutputs:
    def test_names_come_back_as_a_set(self):
        assert check_outputs(["flow", "valid", "flow"], None) == frozenset({"flow", "valid"})
        assert check_outputs(tuple(OUTPUTS), 0.54) == frozenset(OUTPUTS)

    def test_near_miss(self):
        with pytest.raises(
            UserError, match=r"outputs has unknown names \['flwo'\] \(did you mean 'flow'\?\)"
        ):
            check_outputs(["flwo"], None)
        with pytest.raises(UserError, match=r"outputs has unknown names \['image9'\]"):
            render_pair(paper_sequence("S4T1", size=(24, 32)), 0, outputs=("flow", "image9"))

    @pytest.mark.parametrize("bad", [(), [], "flow"])
    def test_empty_or_a_string(self, bad):
        with pytest.raises(UserError, match="names|empty"):
            check_outputs(bad, None)
        with pytest.raises(UserError, match="outputs"):
            render_pair(paper_sequence("S4T1", size=(24, 32)), 0, outputs=bad)

    def test_the_argument_is_named(self):
        with pytest.raises(UserError, match="^keys has unknown names"):
            check_outputs(["flw"], None, "keys")

    def test_one_stereo_message(self):
        message = r"outputs \['disparity', 'image_right1'\] need a stereo camera, but scene 'S4T1' is mono"
        with pytest.raises(UserError, match=message):
            check_outputs(["image_right1", "flow", "disparity"], None, scene="S4T1")
        with pytest.raises(UserError, match=message):
            render_pair(paper_sequence("S4T1", size=(24, 32)), 0, outputs=("image_right1", "disparity"))
        with pytest.raises(UserError, match="but the scenes are mono"):
            check_outputs(["disparity"], None)
        assert check_outputs(["disparity"], 0.3) == {"disparity"}
