"""`torchflow evaluate` through main(), and torchflow.evaluation.evaluate's tables, on tiny frames."""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import io
import math
import sys

import pytest
import torch

from torchflow.errors import UserError
from torchflow.evaluation import evaluate
from torchflow.evaluation.common import progress_bar
from torchflow.evaluation.metrics import DEFAULT_BOUNDARY_RADIUS, FLOW_METRIC_KEYS, flow_metrics
from torchflow.methods import register_method, unregister_method
from torchflow.scene.presets import paper_sequence
from torchflow.tools.cli import main
from torchflow.truth import render_pair
from torchflow.view import FrameView

SIZE = (48, 64)  # (H, W)
SEQUENCES = ("S1T1", "complex-S4T4")
# the paper's Table 3 (Onkarappa & Sappa 2015), transcribed independently of the module's copy
PAPER_S1T1 = {"TV-L1": ("3.3133", "0.2442"), "Classic+NL-Fast": ("1.9884", "0.0841")}
PAPER_S1T1 |= {"PolarOF": ("2.4817", "0.1014"), "MDP-Flow2": ("1.9697", "0.0888")}
PAPER_COMPLEX_S4T4 = {"TV-L1": ("2.0844", "0.5386"), "MDP-Flow2": ("1.3722", "0.1403")}


def zero_flow(image1, image2):
    return torch.zeros(2, *image1.shape[1:])


def image_difference(image1, image2):
    """A "flow" that changes with every bit of both images."""
    return (image1 - image2)[:2] * 10


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """One run of `torchflow evaluate` with a registered zero-flow method and Horn-Schunck."""
    out = tmp_path_factory.mktemp("evaluate") / "report"
    register_method("test-zero", zero_flow)
    try:
        argv = ["evaluate", "--methods", "test-zero,horn-schunck", "--sequences", ",".join(SEQUENCES)]
        status = main(
            [*argv, "--size", "64x48", "--pairs-per-sequence", "2", "--out", str(out), "--no-progress"]
        )
    finally:
        unregister_method("test-zero")
    return status, out


def read_csv(path) -> list[dict]:
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


class TestEvaluateCommand:
    def test_writes_tables(self, report):
        status, out = report
        assert status == 0
        markdown = (out / "table3.md").read_text()
        header = "| method | renders | S1T1 AAE | S1T1 EPE | complex-S4T4 AAE | complex-S4T4 EPE | run time"
        assert header in markdown
        assert "| test-zero | torchflow |" in markdown and "| horn-schunck | torchflow |" in markdown
        rows = read_csv(out / "table3.csv")
        assert [r["method"] for r in rows][:2] == ["test-zero", "horn-schunck"]
        assert all(float(r["S1T1_epe"]) >= 0 and float(r["complex-S4T4_aae"]) >= 0 for r in rows)

    def test_paper_values_beside_ours(self, report):
        markdown = (report[1] / "table3.md").read_text()
        for method, (aae, epe) in PAPER_S1T1.items():
            row = next(line for line in markdown.splitlines() if line.startswith(f"| {method} |"))
            assert row.startswith(f"| {method} | paper (Maya) | {aae} | {epe} | ")
        row = next(line for line in markdown.splitlines() if line.startswith("| TV-L1 |"))
        assert row.endswith(f"| {' | '.join(PAPER_COMPLEX_S4T4['TV-L1'])} | – |")
        assert "Maya renders" in markdown and "torchflow's renders at 64x48" in markdown
        assert "Multimedia Tools and Applications 2015, doi:10.1007/s11042-013-1771-7" in markdown
        assert "not available" not in markdown and "unavailable" not in markdown
        paper = {r["method"]: r for r in read_csv(report[1] / "table3.csv") if r["renders"] == "paper (Maya)"}
        assert list(paper) == list(PAPER_S1T1)
        assert (paper["MDP-Flow2"]["complex-S4T4_aae"], paper["MDP-Flow2"]["complex-S4T4_epe"]) == (
            PAPER_COMPLEX_S4T4["MDP-Flow2"]
        )

    def test_says_which_pairs(self, report):
        markdown = (report[1] / "table3.md").read_text()
        assert "pairs 0, 1 of each sequence (pair k: frames k and k + 1, counted from 0)" in markdown
        assert "Run time (torchflow rows only)" in markdown and "logical CPUs, torch " in markdown

    def test_zero_flow_scores_the_ground_truth_magnitude(self, report):
        # the EPE of zero flow is the mean |flow| over the valid pixels, and its AAE the mean atan(|flow|)
        rows = {
            (r["method"], r["pair"]): r for r in read_csv(report[1] / "pairs.csv") if r["sequence"] == "S1T1"
        }
        table = {r["method"]: r for r in read_csv(report[1] / "table3.csv")}
        scene = paper_sequence("S1T1", size=SIZE)
        means = []
        for k in (0, 1):
            pair = render_pair(scene, k, outputs=("flow", "valid"))
            magnitude = pair["flow"].norm(dim=0)[pair["valid"]].double()
            assert float(rows["test-zero", str(k)]["epe"]) == pytest.approx(float(magnitude.mean()), rel=1e-4)
            expected_aae = float(torch.rad2deg(torch.atan(magnitude)).mean())
            assert float(rows["test-zero", str(k)]["aae"]) == pytest.approx(expected_aae, rel=1e-3)
            means.append(float(magnitude.mean()))
        assert float(table["test-zero"]["S1T1_epe"]) == pytest.approx(sum(means) / 2, rel=1e-4)
        assert float(table["horn-schunck"]["S1T1_epe"]) < float(table["test-zero"]["S1T1_epe"])

    def test_grid(self, report):
        grid = read_csv(report[1] / "grid.csv")
        assert len(grid) == 4
        by_key = {(r["sequence"], r["method"]): r for r in grid}
        complex_ = by_key[("complex-S4T4", "horn-schunck")]
        assert (complex_["speed"], complex_["texture"], complex_["complex"]) == ("4", "4", "True")
        assert float(complex_["fraction_moving"]) > 0 and float(complex_["epe_moving"]) >= 0
        assert by_key[("S1T1", "test-zero")]["epe_moving"] == "nan"  # no moving object in S1T1
        assert float(complex_["runtime_s"]) > 0
        assert (complex_["pairs"], complex_["failed_pairs"]) == ("2", "0")
        assert float(by_key[("S1T1", "test-zero")]["texture_contrast"]) < float(complex_["texture_contrast"])
        pairs = read_csv(report[1] / "pairs.csv")
        assert len(pairs) == 8 and all(r["error"] == "" for r in pairs)

    @pytest.mark.skipif(importlib.util.find_spec("matplotlib") is None, reason="matplotlib not installed")
    def test_plots(self, report):
        for name in ("error_vs_speed.png", "error_vs_texture.png", "error_vs_runtime.png"):
            assert (report[1] / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    @pytest.mark.parametrize(
        ("argv", "message"),
        [
            (["--methods", "nope"], "unknown method 'nope'"),
            (
                ["--methods", "horn-schunck", "--sequences", "S9T9"],
                "--sequences: sequences has unknown names",
            ),
            (["--methods", "horn-schunck", "--size", "64by48"], "--size 64by48"),
            (
                ["--methods", "horn-schunck", "--pairs-per-sequence", "0"],
                "--pairs-per-sequence: pairs_per_sequence must be an int >= 1, got 0",
            ),
            (["--methods", ""], "--methods: methods is empty"),
            (["--methods", " , "], "--methods: methods is empty"),
            (["--methods", "horn-schunck", "--limit", "0"], "--limit: limit must be an int >= 1, got 0"),
        ],
    )
    def test_errors_exit_2_with_one_line(self, tmp_path, capsys, argv, message):
        assert main(["evaluate", *argv, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("torchflow evaluate: error: ") and message in err
        assert len(err.strip().splitlines()) == 1
        assert not (tmp_path / "x").exists()


def raises(image1, image2):
    raise RuntimeError("no flow today\nsecond line")


def returns_none(image1, image2):
    return None


def wrong_shape(image1, image2):
    return torch.zeros(3, *image1.shape[1:])


def one_argument(image1):
    return torch.zeros(2, *image1.shape[1:])


FAILING = {
    "test-raises": raises,
    "test-none": returns_none,
    "test-shape": wrong_shape,
    "test-args": one_argument,
}


@pytest.fixture(scope="module")
def failing_report(tmp_path_factory):
    """`torchflow evaluate` with four broken methods between two that work, on two sequences."""
    out = tmp_path_factory.mktemp("failing") / "report"
    register_method("test-zero", zero_flow)
    for name, fn in FAILING.items():
        register_method(name, fn)
    methods = ["test-zero", *FAILING, "horn-schunck"]
    try:
        argv = ["evaluate", "--methods", ",".join(methods), "--sequences", ",".join(SEQUENCES)]
        argv += ["--size", "64x48", "--pairs-per-sequence", "1", "--no-progress"]
        with contextlib.redirect_stderr(io.StringIO()) as err:
            status = main([*argv, "--out", str(out)])
    finally:
        for name in ("test-zero", *FAILING):
            unregister_method(name)
    return status, out, err.getvalue()


class TestFailingMethods:
    def test_exit_1_after_writing_the_report(self, failing_report):
        status, out, _ = failing_report
        assert status == 1
        for name in ("table3.md", "table3.csv", "grid.csv", "pairs.csv"):
            assert (out / name).is_file()

    def test_one_line_per_failure_naming_method_and_pair(self, failing_report):
        lines = failing_report[2].splitlines()
        failures = [line for line in lines if " failed on " in line]
        assert len(failures) == len(FAILING) * len(SEQUENCES)
        for name in FAILING:
            for sequence in SEQUENCES:
                assert sum(f"method '{name}' failed on {sequence} pair 0: " in line for line in failures) == 1
        by_method = {name: next(line for line in failures if f"'{name}'" in line) for name in FAILING}
        assert "RuntimeError: no flow today second line (at " in by_method["test-raises"]
        assert "test_evaluate.py:" in by_method["test-raises"]  # where in the method it raised
        assert "returned None, expected a (2, H, W) flow" in by_method["test-none"]
        assert "shape (3, 48, 64), expected (2, 48, 64)" in by_method["test-shape"]
        assert "TypeError" in by_method["test-args"] and "positional argument" in by_method["test-args"]
        assert "Traceback" not in failing_report[2]
        assert lines[-1].startswith("torchflow evaluate: 8 of 12 runs failed")

    def test_other_results_are_kept(self, failing_report):
        out = failing_report[1]
        table = {r["method"]: r for r in read_csv(out / "table3.csv")}
        for name in ("test-zero", "horn-schunck"):
            assert float(table[name]["S1T1_epe"]) > 0 and float(table[name]["complex-S4T4_aae"]) > 0
            assert table[name]["failed_pairs"] == "0"
        for name in FAILING:
            assert table[name]["S1T1_epe"] == "nan" and table[name]["failed_pairs"] == "2"
        markdown = (out / "table3.md").read_text()
        assert "| test-raises | torchflow | failed | failed | failed | failed | – |" in markdown
        assert "Failed runs" in markdown and "- method 'test-none' failed on S1T1 pair 0: " in markdown
        pairs = read_csv(out / "pairs.csv")
        assert len(pairs) == 12
        assert {r["method"] for r in pairs if r["error"]} == set(FAILING)
        assert all(r["epe"] == "nan" for r in pairs if r["error"])

    def test_api_keeps_going(self):
        register_method("test-raises", raises)
        try:
            rows = evaluate.evaluate(
                ["test-raises", "horn-schunck"], ("S1T1",), pairs_per_sequence=1, size=SIZE, progress=False
            )
        finally:
            unregister_method("test-raises")
        assert [r["method"] for r in rows] == ["test-raises", "horn-schunck"]
        assert rows[0]["error"].startswith("method 'test-raises' failed on S1T1 pair 0: RuntimeError")
        assert math.isnan(rows[0]["epe"]) and rows[1]["error"] == "" and rows[1]["epe"] > 0


class TestEvaluateApi:
    def test_size_is_height_width(self):
        shapes = []
        register_method("test-shape-probe", lambda a, b: shapes.append(tuple(a.shape)) or zero_flow(a, b))
        try:
            evaluate.evaluate(
                ["test-shape-probe"], ("S1T1",), pairs_per_sequence=1, size=(48, 64), progress=False
            )
        finally:
            unregister_method("test-shape-probe")
        assert shapes[-1] == (3, 48, 64)  # the last call is the timed one, at full size

    def test_defaults_are_the_papers(self):
        assert evaluate.DEFAULT_SIZE == (480, 640)
        calls = []
        register_method("test-default-pairs", lambda a, b: calls.append(1) or zero_flow(a, b))
        try:
            rows = evaluate.evaluate(["test-default-pairs"], ("S1T1",), size=SIZE, progress=False)
        finally:
            unregister_method("test-default-pairs")
        assert [r["pair"] for r in rows] == [0, 1]

    def test_command_defaults_to_two_pairs(self, tmp_path):
        register_method("test-zero", zero_flow)
        try:
            argv = ["evaluate", "--methods", "test-zero", "--sequences", "S1T1", "--size", "64x48"]
            assert main([*argv, "--out", str(tmp_path), "--no-progress"]) == 0
        finally:
            unregister_method("test-zero")
        assert [r["pair"] for r in read_csv(tmp_path / "pairs.csv")] == ["0", "1"]

    def test_rows_equal_pairs_rendered_one_by_one(self):
        method = register_method("test-difference", image_difference)
        try:
            rows = evaluate.evaluate(
                [method], ("S1T1", "complex-S4T4"), pairs_per_sequence=3, size=SIZE, progress=False
            )
        finally:
            unregister_method("test-difference")
        assert [(r["sequence"], r["pair"]) for r in rows] == [
            (s, k) for s in ("S1T1", "complex-S4T4") for k in range(3)
        ]
        for row in rows:
            scene = paper_sequence(row["sequence"], size=SIZE)
            pair = render_pair(scene, row["pair"], outputs=evaluate.OUTPUTS)
            moving = tuple(obj.object_id for obj in scene.objects if obj.trajectory.moving)
            truth = (pair["flow"], pair["valid"], pair["object_id"], moving, pair["mask"])
            flow = image_difference(pair["image1"], pair["image2"])
            expected = flow_metrics(flow, *truth, DEFAULT_BOUNDARY_RADIUS)
            for key in FLOW_METRIC_KEYS:  # equal as floats, NaN where the region is empty
                assert row[key] == expected[key] or math.isnan(row[key]) and math.isnan(expected[key]), key

    def test_each_frame_viewed_once(self, monkeypatch):
        views, real = [], FrameView.of
        viewed = lambda scene, frame, **kw: views.append((scene.name, frame)) or real(scene, frame, **kw)  # noqa: E731
        monkeypatch.setattr(FrameView, "of", viewed)
        try:
            evaluate.evaluate(
                [register_method("test-zero", zero_flow)], ("S1T1", "S4T4"), pairs_per_sequence=3, size=SIZE,
                progress=False,
            )  # fmt: skip
        finally:
            unregister_method("test-zero")
        assert views == [(name, k) for name in ("S1T1", "S4T4") for k in range(4)]

    def test_bad_size(self):
        with pytest.raises(UserError, match=r"^size must be \(H, W\) in pixels, got \(48,\)"):
            evaluate.evaluate(["horn-schunck"], ("S1T1",), size=(48,), progress=False)

    def test_nan_flow_scores_inf_and_every_pixel_an_outlier(self):
        register_method("test-nan", lambda a, b: torch.full((2, *a.shape[1:]), math.nan))
        try:
            rows = evaluate.evaluate(["test-nan"], ("S1T1",), pairs_per_sequence=1, size=SIZE, progress=False)
        finally:
            unregister_method("test-nan")
        assert rows[0]["epe"] == math.inf and rows[0]["aae"] == math.inf and rows[0]["fl_all"] == 100.0
        assert rows[0]["error"] == ""

    def test_limit_and_pairs(self):
        try:
            rows = evaluate.evaluate(
                [register_method("test-limit", zero_flow)], ("S1T1",), pairs_per_sequence=3, limit=2,
                size=SIZE, progress=False,
            )  # fmt: skip
        finally:
            unregister_method("test-limit")
        assert [r["pair"] for r in rows] == [0, 1]

    def test_missing_dependency(self, tmp_path, capsys):
        register_method("test-missing", zero_flow, requires=("torchflow_no_such_module",))
        try:
            status = main(["evaluate", "--methods", "test-missing", "--out", str(tmp_path / "x")])
            with pytest.raises(UserError, match="torchflow_no_such_module"):
                evaluate.evaluate(["test-missing"], ("S1T1",), size=SIZE, progress=False)
        finally:
            unregister_method("test-missing")
        err = capsys.readouterr().err
        assert status == 2 and "method 'test-missing' needs torchflow_no_such_module" in err

    def test_table3_without_paper_sequences(self):
        summary = [
            {"sequence": "S2T3", "method": "m", "aae": 1.0, "epe": 2.0, "runtime_s": 0.5, "failed_pairs": 0}
        ]
        sequences, rows = evaluate.table3(summary)
        assert sequences == ["S2T3"] and rows[0]["S2T3_epe"] == 2.0
        assert [r["method"] for r in rows] == ["m"]  # the paper has no S2T3: no paper rows

    def test_table3_paper_rows_for_a_subset(self):
        summary = [
            {"sequence": "S4T4", "method": "m", "aae": 1.0, "epe": 2.0, "runtime_s": 0.5, "failed_pairs": 0}
        ]
        sequences, rows = evaluate.table3(summary)
        paper = {r["method"]: r for r in rows if r["renders"] == "paper (Maya)"}
        assert sequences == ["S4T4"] and set(paper) == {"TV-L1", "Classic+NL-Fast", "PolarOF", "MDP-Flow2"}
        assert (paper["TV-L1"]["S4T4_aae"], paper["TV-L1"]["S4T4_epe"]) == (1.4535, 0.2746)
        assert (paper["Classic+NL-Fast"]["S4T4_aae"], paper["PolarOF"]["S4T4_epe"]) == (0.9879, 0.1402)
        assert math.isnan(paper["TV-L1"]["runtime_s"])

    def test_progress_lines_without_tqdm(self, monkeypatch, capsys):
        monkeypatch.setitem(sys.modules, "tqdm", None)  # import tqdm now raises ImportError
        bar = progress_bar(2, enabled=True)
        bar.set_postfix_str("S1T1 pair 0 dis")
        bar.update(1)
        bar.close()
        assert capsys.readouterr().err == "evaluate: 1/2 S1T1 pair 0 dis\n"
