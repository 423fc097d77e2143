"""`torchflow evaluate` through main(), and torchflow.evaluation.evaluate's tables, on tiny frames."""

from __future__ import annotations

import csv
import importlib.util
import sys

import pytest
import torch

from torchflow.evaluation import evaluate
from torchflow.methods import register_method, unregister_method
from torchflow.scene.presets import paper_sequence
from torchflow.tools.cli import main
from torchflow.truth import render_pair

SIZE = (64, 48)
SEQUENCES = ("S1T1", "complex-S4T4")


def zero_flow(image1, image2):
    return torch.zeros(2, *image1.shape[1:])


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """One run of `torchflow evaluate` with a registered zero-flow method and Horn-Schunck."""
    out = tmp_path_factory.mktemp("evaluate") / "report"
    register_method("test-zero", zero_flow)
    try:
        argv = ["evaluate", "--methods", "test-zero,horn-schunck", "--sequences", ",".join(SEQUENCES)]
        status = main([*argv, "--size", "64x48", "--out", str(out), "--no-progress"])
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
        assert "| method | S1T1 AAE | S1T1 EPE | complex-S4T4 AAE | complex-S4T4 EPE |" in markdown
        assert "| test-zero |" in markdown and "| horn-schunck |" in markdown
        assert evaluate.PAPER_VALUES_NOTE in markdown
        rows = read_csv(out / "table3.csv")
        assert [r["method"] for r in rows] == ["test-zero", "horn-schunck"]
        assert all(float(r["S1T1_epe"]) >= 0 and float(r["complex-S4T4_aae"]) >= 0 for r in rows)

    def test_zero_flow_scores_the_ground_truth_magnitude(self, report):
        # the EPE of zero flow is the mean |flow| over the valid pixels, and its AAE the mean atan(|flow|)
        rows = {r["method"]: r for r in read_csv(report[1] / "table3.csv")}
        pair = render_pair(
            paper_sequence("S1T1", width=SIZE[0], height=SIZE[1]), 0, outputs=("flow", "valid")
        )
        magnitude = pair["flow"].norm(dim=0)[pair["valid"]].double()
        assert float(rows["test-zero"]["S1T1_epe"]) == pytest.approx(float(magnitude.mean()), rel=1e-4)
        expected_aae = float(torch.rad2deg(torch.atan(magnitude)).mean())
        assert float(rows["test-zero"]["S1T1_aae"]) == pytest.approx(expected_aae, rel=1e-3)
        assert float(rows["horn-schunck"]["S1T1_epe"]) < float(rows["test-zero"]["S1T1_epe"])

    def test_grid(self, report):
        grid = read_csv(report[1] / "grid.csv")
        assert len(grid) == 4
        by_key = {(r["sequence"], r["method"]): r for r in grid}
        complex_ = by_key[("complex-S4T4", "horn-schunck")]
        assert (complex_["speed"], complex_["texture"], complex_["complex"]) == ("4", "4", "True")
        assert float(complex_["fraction_moving"]) > 0 and float(complex_["epe_moving"]) >= 0
        assert by_key[("S1T1", "test-zero")]["epe_moving"] == "nan"  # no moving object in S1T1
        assert float(complex_["runtime_s"]) > 0 and complex_["pairs"] == "1"
        assert float(by_key[("S1T1", "test-zero")]["texture_contrast"]) < float(complex_["texture_contrast"])
        assert len(read_csv(report[1] / "pairs.csv")) == 4

    @pytest.mark.skipif(importlib.util.find_spec("matplotlib") is None, reason="matplotlib not installed")
    def test_plots(self, report):
        for name in ("error_vs_speed.png", "error_vs_texture.png", "error_vs_runtime.png"):
            assert (report[1] / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    @pytest.mark.parametrize(
        ("argv", "message"),
        [
            (["--methods", "nope"], "unknown method 'nope'"),
            (["--methods", "horn-schunck", "--sequences", "S9T9"], "unknown --sequences S9T9"),
            (["--methods", "horn-schunck", "--size", "64by48"], "--size 64by48"),
            (["--methods", "horn-schunck", "--pairs-per-sequence", "0"], "--pairs-per-sequence must be >= 1"),
        ],
    )
    def test_errors_exit_2_with_one_line(self, tmp_path, capsys, argv, message):
        assert main(["evaluate", *argv, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("torchflow evaluate: error: ") and message in err
        assert len(err.strip().splitlines()) == 1
        assert not (tmp_path / "x").exists()


class TestEvaluateApi:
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
            with pytest.raises(ImportError, match="torchflow_no_such_module"):
                evaluate.evaluate(["test-missing"], ("S1T1",), size=SIZE, progress=False)
        finally:
            unregister_method("test-missing")
        err = capsys.readouterr().err
        assert status == 2 and "method test-missing needs torchflow_no_such_module" in err

    def test_table3_without_paper_sequences(self):
        summary = [{"sequence": "S2T3", "method": "m", "aae": 1.0, "epe": 2.0, "runtime_s": 0.5}]
        sequences, rows = evaluate.table3(summary)
        assert sequences == ["S2T3"] and rows[0]["S2T3_epe"] == 2.0
        assert rows[0]["paper_table3"] == "not in the paper's Table 3"
        assert evaluate.table3([{**summary[0], "method": "tvl1"}])[1][0]["paper_table3"].startswith("TV-L1")

    def test_progress_lines_without_tqdm(self, monkeypatch, capsys):
        monkeypatch.setitem(sys.modules, "tqdm", None)  # import tqdm now raises ImportError
        bar = evaluate._progress(2, enabled=True)
        bar.set_postfix_str("S1T1 pair 0 dis")
        bar.update(1)
        bar.close()
        assert capsys.readouterr().err == "evaluate: 1/2 S1T1 pair 0 dis\n"
