"""torchflow.evaluation.evaluate_stereo and .folder, `torchflow evaluate --stereo-methods` and `--data`,
tiny sizes."""

from __future__ import annotations

import contextlib
import csv
import io
import math

import numpy as np
import pytest
import torch

from torchflow.errors import UserError
from torchflow.evaluation.evaluate_stereo import evaluate_stereo, score_stereo_pairs, stereo_markdown
from torchflow.evaluation.folder import evaluate_folder, folder_stereo_pairs
from torchflow.evaluation.metrics import SCENE_FLOW_METRIC_KEYS
from torchflow.io import write_flo, write_png
from torchflow.methods import (
    StereoMethod,
    register_method,
    register_stereo_method,
    unregister_method,
    unregister_stereo_method,
)
from torchflow.methods.registry import Method
from torchflow.tools.cli import main

SCALE = 100.0  # the coded pairs carry disparity / SCALE in the red channel of every image


def read_disparity(left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
    """The disparity a coded pair carries: exact, so D1 and D2 are 0."""
    return left[0] * SCALE


def zero_flow(image1: torch.Tensor, image2: torch.Tensor) -> torch.Tensor:
    return torch.zeros(2, *image1.shape[1:])


def coded_pair(height: int = 4, width: int = 5) -> dict:
    """A still scene: disparity 20 at t and 10 at t + 1, coded in the images; (0, 0) sky."""
    disparity, disparity_next = torch.full((height, width), 20.0), torch.full((height, width), 10.0)
    disparity[0, 0] = disparity_next[0, 0] = math.nan
    image1 = torch.nan_to_num(disparity / SCALE).expand(3, -1, -1).clone()
    image2 = torch.nan_to_num(disparity_next / SCALE).expand(3, -1, -1).clone()
    flow = torch.zeros(2, height, width)
    flow[:, 0, 0] = math.nan
    valid = torch.isfinite(disparity)
    return {"image1": image1, "image2": image2, "image_right1": image1, "image_right2": image2,
            "disparity": disparity, "disparity_next": disparity_next, "disparity_valid": valid,
            "flow": flow, "valid": valid}  # fmt: skip


class TestScoreStereoPairs:
    def test_exact_method_scores_zero(self):
        exact, zero = StereoMethod("exact", read_disparity), Method("zero", zero_flow)
        rows = score_stereo_pairs([("coded", 0, coded_pair())], [exact], [zero], total=1, progress=False)
        assert len(rows) == 1 and rows[0]["error"] == ""
        assert all(rows[0][key] == 0.0 for key in SCENE_FLOW_METRIC_KEYS)

    def test_wrong_disparity_counts(self):
        double = StereoMethod("double", lambda left, right: 2 * read_disparity(left, right))
        rows = score_stereo_pairs([("coded", 0, coded_pair())], [double], [Method("zero", zero_flow)],
                                  total=1, progress=False)  # fmt: skip
        assert rows[0]["d1_all"] == rows[0]["d2_all"] == rows[0]["sf_all"] == 100.0
        assert rows[0]["fl_all"] == 0.0

    def test_without_flow_only_d1(self):
        rows = score_stereo_pairs([("coded", 0, coded_pair())], [StereoMethod("exact", read_disparity)],
                                  total=1, progress=False)  # fmt: skip
        assert rows[0]["flow_method"] == "" and rows[0]["d1_all"] == 0.0
        assert math.isnan(rows[0]["d2_all"]) and math.isnan(rows[0]["sf_noc"])

    def test_failure_stays_on_its_row(self):
        def broken(left, right):
            raise RuntimeError("no match today")

        methods = [StereoMethod("broken", broken), StereoMethod("exact", read_disparity)]
        rows = score_stereo_pairs([("coded", 0, coded_pair())], methods, [Method("zero", zero_flow)],
                                  total=1, progress=False)  # fmt: skip
        assert "method 'broken' failed on coded pair 0: RuntimeError: no match today" in rows[0]["error"]
        assert math.isnan(rows[0]["d1_all"]) and rows[1]["sf_all"] == 0.0
        assert "Failed runs" in stereo_markdown(rows, "coded")

    def test_missing_truth(self):
        pair = coded_pair()
        del pair["disparity_next"]
        with pytest.raises(UserError, match="lacks disparity_next"):
            score_stereo_pairs([("coded", 0, pair)], [StereoMethod("exact", read_disparity)], progress=False)


class TestEvaluateStereo:
    def test_rendered_rows(self):
        flat = StereoMethod("flat", lambda left, right: torch.full(left.shape[1:], 4.0))
        rows = evaluate_stereo([flat], [Method("zero", zero_flow)], ["S1T1"], pairs_per_sequence=1,
                               size=(48, 64), progress=False)  # fmt: skip
        assert len(rows) == 1 and rows[0]["sequence"] == "S1T1" and rows[0]["error"] == ""
        assert all(0.0 <= rows[0][key] <= 100.0 for key in SCENE_FLOW_METRIC_KEYS)
        assert rows[0]["sf_all"] >= max(rows[0]["d1_all"], rows[0]["fl_all"]) - 1e-9

    def test_bad_baseline(self):
        with pytest.raises(UserError, match="baseline"):
            evaluate_stereo([StereoMethod("flat", read_disparity)], baseline=0.0, size=(48, 64))


def write_folder(root):
    """A one-pair folder in the `torchflow export` layout: still images and zero flow."""
    folder = root / "seq"
    (folder / "image").mkdir(parents=True)
    (folder / "flow").mkdir()
    generator = np.random.default_rng(0)
    image = (generator.random((24, 32, 3)) * 255).astype(np.uint8)
    for k in (0, 1):
        write_png(folder / "image" / f"{k:06d}.png", image)
    write_flo(folder / "flow" / "000000.flo", torch.zeros(2, 24, 32))
    return folder


class TestEvaluateFolder:
    def test_zero_flow_scores_zero(self, tmp_path):
        write_folder(tmp_path)
        rows = evaluate_folder([Method("zero", zero_flow)], tmp_path, progress=False)
        assert len(rows) == 1 and rows[0]["sequence"] == "seq" and rows[0]["pair"] == 0
        assert rows[0]["epe"] == 0.0 and rows[0]["fl_all"] == 0.0

    def test_no_stereo_truth(self, tmp_path):
        write_folder(tmp_path)
        assert folder_stereo_pairs(tmp_path) == []

    def test_stereo_truth_zero_is_invalid(self):
        pair = {**coded_pair(), "meta": {"sequence": "coded", "frame": 3}}
        pair["disparity"] = torch.nan_to_num(pair["disparity"])  # stored as 0, as KITTI's PNGs do
        ((sequence, frame, truth),) = folder_stereo_pairs([pair])
        assert (sequence, frame) == ("coded", 3) and math.isnan(truth["disparity"][0, 0])


@pytest.fixture
def test_methods():
    register_method("test-zero-flow", zero_flow)
    register_stereo_method("test-flat", lambda left, right: torch.full(left.shape[1:], 4.0))
    yield
    unregister_method("test-zero-flow")
    unregister_stereo_method("test-flat")


class TestCli:
    def test_stereo_tables(self, tmp_path, test_methods):
        argv = [
            "evaluate",
            "--methods",
            "test-zero-flow",
            "--stereo-methods",
            "test-flat",
            "--sequences",
            "S1T1",
        ]
        argv += ["--size", "64x48", "--pairs-per-sequence", "1", "--baseline", "0.3", "--no-progress"]
        with contextlib.redirect_stdout(io.StringIO()) as out:
            assert main([*argv, "--out", str(tmp_path)]) == 0
        assert "| test-flat | test-zero-flow |" in out.getvalue() and "baseline 0.3 m" in out.getvalue()
        with open(tmp_path / "stereo.csv") as handle:
            (row,) = list(csv.DictReader(handle))
        assert row["stereo_method"] == "test-flat" and float(row["d1_all"]) >= 0
        assert (tmp_path / "table3.md").is_file()

    def test_data_folder_without_stereo_truth(self, tmp_path, test_methods):
        write_folder(tmp_path / "data")
        argv = ["evaluate", "--data", str(tmp_path / "data"), "--methods", "test-zero-flow"]
        argv += ["--stereo-methods", "test-flat", "--out", str(tmp_path / "report"), "--no-progress"]
        with (
            contextlib.redirect_stdout(io.StringIO()) as out,
            contextlib.redirect_stderr(io.StringIO()) as err,
        ):
            assert main(argv) == 0
        assert "| test-zero-flow | 0.0000 |" in out.getvalue()
        assert "holds no stereo truth" in err.getvalue()
        assert (tmp_path / "report" / "folder.csv").is_file() and not (
            tmp_path / "report" / "stereo.md"
        ).exists()

    def test_data_folder_with_stereo_truth(self, tmp_path, test_methods):
        from torchflow.data.export import DEFAULT_EXPORT_OUTPUTS, export

        stereo = ("disparity", "disparity_next", "disparity_mask", "image_right1", "image_right2")
        outputs = (*DEFAULT_EXPORT_OUTPUTS, *stereo)
        export(tmp_path / "data", preset="random", count=1, size=(32, 48), formats=("flo",), outputs=outputs,
               baseline=0.54, supersample=1, progress=False)  # fmt: skip
        argv = ["evaluate", "--data", str(tmp_path / "data"), "--methods", "test-zero-flow"]
        argv += ["--stereo-methods", "test-flat", "--out", str(tmp_path / "report"), "--no-progress"]
        with contextlib.redirect_stdout(io.StringIO()) as out:
            assert main(argv) == 0
        assert "| test-flat | test-zero-flow |" in out.getvalue()
        with open(tmp_path / "report" / "stereo_pairs.csv") as handle:
            (row,) = list(csv.DictReader(handle))
        assert all(0.0 <= float(row[key]) <= 100.0 for key in SCENE_FLOW_METRIC_KEYS)

    @pytest.mark.parametrize(
        ("extra", "message"),
        [
            (["--stereo-methods", ""], "--stereo-methods: stereo_methods is empty"),
            (["--stereo-methods", "nope"], "unknown stereo method 'nope'"),
            (["--baseline", "-1", "--stereo-methods", "test-flat"], "--baseline: baseline must be a number"),
            (["--data", "/no/such/folder"], "--data /no/such/folder"),
            (["--data", ".", "--factors"], "--factors"),
        ],
    )
    def test_bad_arguments(self, tmp_path, test_methods, extra, message):
        argv = ["evaluate", "--methods", "test-zero-flow", *extra, "--out", str(tmp_path)]
        with contextlib.redirect_stderr(io.StringIO()) as err:
            assert main(argv) == 2
        assert message in err.getvalue()
