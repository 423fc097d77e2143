"""The stereo, 3D and semantic outputs of `torchflow.data.export` (`outputs`, `baseline`, preset "random")
and `FlowFolderDataset` reading them back with the keys of `SyntheticDrivingDataset`, at 32×24."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from torchflow.data import SyntheticDrivingDataset
from torchflow.data.export import export
from torchflow.data.export_outputs import DEFAULT_EXPORT_OUTPUTS
from torchflow.data.flow_folder import FlowFolderDataset
from torchflow.errors import UserError
from torchflow.io import read_kitti_disparity, read_png
from torchflow.scene.classes import SemanticClass, class_table

WIDTH, HEIGHT = 32, 24
BASELINE = 0.54
KEYS = (
    "image1", "image2", "flow", "valid", "mask", "depth", "object_id", "flow_backward", "valid_backward",
    "depth_next", "points", "scene_flow", "disparity", "disparity_next", "disparity_mask", "disparity_valid",
    "image_right1", "image_right2", "class_id", "objects",
)  # fmt: skip
"""Every key an export with all outputs gives back."""
EXACT = ("flow", "flow_backward", "depth", "depth_next", "points", "scene_flow")
"""Keys stored as float32 EXR: read back bit for bit."""
EQUAL = ("valid", "mask", "object_id", "valid_backward", "disparity_mask", "disparity_valid", "class_id")
OPTIONS = dict(size=(HEIGHT, WIDTH), supersample=1, formats=("exr",), progress=False)
ADDED = ("disparity", "disparity_next", "disparity_mask", "flow_backward", "image_right1", "image_right2",
         "class_id", "points", "scene_flow", "depth_next", "objects")  # fmt: skip
"""The outputs this file adds to the default ones."""
FOLDERS = ("disp_0", "disp_1", "disparity_mask", "flow_backward", "image_right", "class_id", "class_colour",
           "points", "scene_flow", "depth_next", "objects")  # fmt: skip
"""Their folders."""


@pytest.fixture(scope="module")
def paper(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("stereo")
    export(out, ["S4T1"], outputs=(*DEFAULT_EXPORT_OUTPUTS, *ADDED), baseline=BASELINE, **OPTIONS)
    return out


@pytest.fixture(scope="module")
def random(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("random")
    outputs = (*DEFAULT_EXPORT_OUTPUTS, *ADDED)
    export(out, preset="random", count=2, seed=3, outputs=outputs, baseline=BASELINE, **OPTIONS)
    return out


def assert_same_sample(read: dict, truth: dict) -> None:
    """`read` (from the files) equals the dataset's `truth` within the precision of the file formats."""
    assert set(read) == set(truth) == {*KEYS, "meta"}
    for key in EXACT:
        assert read[key].dtype == truth[key].dtype and torch.equal(read[key], truth[key]), key
    for key in EQUAL:
        assert torch.equal(read[key], truth[key]), key
    for key in ("image1", "image2", "image_right1", "image_right2"):  # 8-bit PNG
        assert (read[key] - truth[key]).abs().max() <= 0.5 / 255 + 1e-6, key
    for key in ("disparity", "disparity_next"):  # KITTI: 1/256 px, 0 invalid
        assert torch.equal(read[key] == 0, truth[key] == 0), key
        assert (read[key] - truth[key]).abs().max() <= 1 / 512 + 1e-4, key
    assert set(read["objects"]) == set(truth["objects"])
    for key, value in truth["objects"].items():
        if isinstance(value, list):  # names: of the objects, of their moving parts
            assert read["objects"][key] == value, key
        else:
            assert read["objects"][key].dtype == value.dtype and torch.equal(read["objects"][key], value), key


class TestRoundTrip:
    def test_paper_sequence_reads_back_as_the_dataset(self, paper):
        data = FlowFolderDataset(paper)
        dataset = SyntheticDrivingDataset(
            sequences=["S4T1"], outputs=KEYS, size=(HEIGHT, WIDTH), supersample=1, baseline=BASELINE
        )
        assert len(data) == len(dataset) == 9
        for k in (0, 4, 8):
            assert_same_sample(data[k], dataset[k])

    def test_random_preset_reads_back_as_the_dataset(self, random):
        data = FlowFolderDataset(random)
        dataset = SyntheticDrivingDataset(
            "random", outputs=KEYS, size=(HEIGHT, WIDTH), supersample=1, length=2, seed=3, baseline=BASELINE
        )
        assert len(data) == 2
        for i in range(2):
            truth = dataset[i]
            assert data[i]["meta"] == {"sequence": f"random-3-{i}", "frame": truth["meta"]["frame"]}
            assert_same_sample(data[i], truth)


class TestLayout:
    def test_folders_units_and_settings(self, paper):
        settings = json.loads((paper / "settings.json").read_text())
        assert settings == {"preset": "paper", "width": WIDTH, "height": HEIGHT, "supersample": 1,
                            "step": 1, "baseline": BASELINE}  # fmt: skip
        assert json.loads((paper / "classes.json").read_text()) == class_table()
        sequence = paper / "S4T1"
        for kind in FOLDERS:
            frames = 10 if kind == "image_right" else 9
            assert len(list((sequence / kind).iterdir())) == frames, kind
        disparity = read_png(sequence / "disp_0/frame_0000.png")
        assert disparity.dtype == np.uint16 and disparity.shape == (HEIGHT, WIDTH)
        classes = read_png(sequence / "class_id/frame_0000.png")
        assert classes.dtype == np.uint8 and (classes == SemanticClass.SKY).any()
        assert ((disparity == 0) == (classes == SemanticClass.SKY)).all()  # invalid exactly on sky
        objects = json.loads((sequence / "objects/frame_0000.json").read_text())
        assert objects["name"][0] == "street" and np.shape(objects["world_T_object"])[1:] == (2, 4, 4)

    def test_manifest_lists_the_added_files(self, paper):
        manifest = json.loads((paper / "manifest.json").read_text())
        kinds = {entry["kind"] for entry in manifest["files"]}
        assert set(FOLDERS) <= kinds
        assert manifest["baseline"] == BASELINE

    def test_random_settings_and_sequences(self, random):
        settings = json.loads((random / "settings.json").read_text())
        assert settings["preset"] == "random" and settings["seed"] == 3
        manifest = json.loads((random / "manifest.json").read_text())
        assert list(manifest["sequences"]) == ["random-3-0", "random-3-1"]

    def test_disparity_files_decode_as_kitti(self, paper):
        read, valid = read_kitti_disparity(paper / "S4T1/disp_1/frame_0002.png")
        stored = read_png(paper / "S4T1/disp_1/frame_0002.png")
        assert torch.equal(read, torch.from_numpy(stored.astype(np.float32) / 256))
        assert torch.equal(valid, torch.from_numpy(stored > 0))


class TestStep:
    def test_pairs_of_the_step_read_back(self, tmp_path):
        outputs = (*DEFAULT_EXPORT_OUTPUTS, "image_right2", "flow_backward")
        export(tmp_path, ["S4T1"], outputs=outputs, baseline=BASELINE, step=3, **OPTIONS)
        data = FlowFolderDataset(tmp_path)
        dataset = SyntheticDrivingDataset(
            sequences=["S4T1"], outputs=("image2", "image_right2", "flow_backward"), size=(HEIGHT, WIDTH),
            supersample=1, baseline=BASELINE, step=3,
        )  # fmt: skip
        assert len(data) == len(dataset) == 7
        item, truth = data[6], dataset[6]
        assert torch.equal(item["flow_backward"], truth["flow_backward"])
        assert (item["image_right2"] - truth["image_right2"]).abs().max() <= 0.5 / 255 + 1e-6


class TestUserMistakes:
    def test_random_needs_a_count(self, tmp_path):
        with pytest.raises(UserError, match="needs count, an int >= 1"):
            export(tmp_path / "out", preset="random", count=0, **OPTIONS)
        with pytest.raises(UserError, match="needs count, an int >= 1"):
            export(tmp_path / "out", preset="random", **OPTIONS)
        assert not (tmp_path / "out").exists()

    def test_library_names_the_argument(self, tmp_path):
        with pytest.raises(
            UserError, match="outputs image_right1,image_right2 need a stereo camera: give a baseline"
        ):
            export(tmp_path, ["S4T1"], outputs=("image1", "image_right1", "image_right2"), **OPTIONS)
        with pytest.raises(UserError, match="outputs disparity need a stereo camera: give a baseline"):
            export(tmp_path, ["S4T1"], outputs=("disparity", "flow"), **OPTIONS)
        with pytest.raises(UserError, match="baseline must be None"):
            export(tmp_path, ["S4T1"], baseline=0.0, **OPTIONS)
        with pytest.raises(UserError, match="baseline must be None"):
            export(tmp_path, ["S4T1"], baseline=-1.0, outputs=("disparity", "flow"), **OPTIONS)
        with pytest.raises(UserError, match="outputs must be a sequence of names"):
            export(tmp_path, ["S4T1"], outputs="points", **OPTIONS)
        with pytest.raises(UserError, match=r"outputs has unknown names \[.normals.\]"):
            export(tmp_path, ["S4T1"], outputs=("points", "normals"), **OPTIONS)

    def test_other_baseline_into_the_same_folder_refused(self, paper):
        outputs = (*DEFAULT_EXPORT_OUTPUTS, "disparity")
        with pytest.raises(UserError, match="settings.json has baseline=0.54, this export baseline=0.3"):
            export(paper, ["S4T1"], outputs=outputs, baseline=0.3, resume=True, **OPTIONS)
        export(paper, ["S4T1"], outputs=outputs, baseline=BASELINE, resume=True, **OPTIONS)


class TestRandomPreset:
    def test_random_preset_with_outputs(self, tmp_path):
        outputs = (*DEFAULT_EXPORT_OUTPUTS, "points", "objects")
        stats = export(
            tmp_path, preset="random", count=1, seed=5, outputs=outputs, **{**OPTIONS, "formats": ["kitti"]}
        )
        assert stats["pairs"] == 1
        item = FlowFolderDataset(tmp_path)[0]
        assert item["points"].shape == (3, HEIGHT, WIDTH) and "objects" in item
