"""The factor study: rows per pair, factor, strength and method; strength 0 is the plain pair; the
report's files; bad factors named."""

from __future__ import annotations

import math

import pytest
import torch

from torchflow import render_pair
from torchflow.evaluation import evaluate_factors as study
from torchflow.evaluation.metrics import epe
from torchflow.methods import Method
from torchflow.scene.presets import paper_sequence
from torchflow.tools.cli import main

SIZE = (30, 40)


def _zero(image1, image2):
    return torch.zeros(2, *image1.shape[1:])


def _brightness(image1, image2):
    """A flow that depends on the images: their mean difference times a constant, as a u shift."""
    flow = torch.zeros(2, *image1.shape[1:])
    flow[0] = 10 * float((image2 - image1).mean())
    return flow


ZERO = Method("zero-study", _zero)
BRIGHTNESS = Method("brightness-study", _brightness)


class TestFactorStudy:
    def test_rows_and_the_plain_pair(self):
        rows = study.factor_study(
            [ZERO, BRIGHTNESS],
            ["S4T4"],
            {"fog": (0.0, 0.05), "exposure": (0.0, 0.5)},
            size=SIZE,
            progress=False,
        )
        assert len(rows) == 2 * 2 * 2
        assert {(r["factor"], r["strength"], r["method"]) for r in rows} == {
            (f, s, m) for f in ("fog", "exposure") for s in (0.0, 0.05 if f == "fog" else 0.5)
            for m in ("zero-study", "brightness-study")
        }  # fmt: skip
        plain = render_pair(paper_sequence("S4T4", size=(30, 40)), 0, outputs=("flow", "valid"))
        zero_epe = float(epe(torch.zeros_like(plain["flow"]), plain["flow"], plain["valid"]))
        for row in rows:
            assert not row["error"] and row["sequence"] == "S4T4" and row["pair"] == 0
            if row["method"] == "zero-study":  # the same ground truth under every factor
                assert row["epe"] == pytest.approx(zero_epe, rel=1e-6)
        by = {(r["factor"], r["strength"], r["method"]): r for r in rows}
        assert by[("fog", 0.0, "brightness-study")]["epe"] == by[("exposure", 0.0, "brightness-study")]["epe"]
        # exposure brightens frame t + 1: brightness constancy breaks, the image-dependent flow moves
        assert by[("exposure", 0.5, "zero-study")]["nrmse"] > 5 * by[("exposure", 0.0, "zero-study")]["nrmse"]
        assert (
            by[("exposure", 0.5, "brightness-study")]["epe"]
            != by[("exposure", 0.0, "brightness-study")]["epe"]
        )

    def test_a_failing_method_fails_its_rows_only(self):
        def broken(image1, image2):
            raise RuntimeError("no flow")

        rows = study.factor_study(
            [Method("broken-study", broken), ZERO], ["S1T1"], ["fog"], size=SIZE, progress=False
        )
        assert len(rows) == 2 * len(study.FACTOR_STUDY["fog"])
        for row in rows:
            assert bool(row["error"]) == (row["method"] == "broken-study")
            assert math.isnan(row["epe"]) == (row["method"] == "broken-study")

    @pytest.mark.parametrize(
        ("factors", "match"),
        [
            (["rain"], "rain"),
            ({"rain": (0.0,)}, "rain"),
            ({"fog": ()}, "fog"),
            ({}, "factors"),
            ({"fog": (-1.0,)}, "fog"),
        ],
    )
    def test_bad_factors_are_named(self, factors, match):
        with pytest.raises(ValueError, match=match):
            study.factor_study([ZERO], ["S1T1"], factors, size=SIZE, progress=False)

    def test_report_files(self, tmp_path):
        rows = study.factor_study([ZERO], ["S4T4"], {"noise": (0.0, 0.05)}, size=SIZE, progress=False)
        written = study.write_factor_report(rows, tmp_path, size=SIZE)
        assert set(written) >= {"factors.csv", "factors_summary.csv", "factors.md"}
        for name in written:
            assert (tmp_path / name).stat().st_size > 0
        text = (tmp_path / "factors.md").read_text()
        assert "| noise | 0.05 |" in text and "Sensor.read" in text and "at 40x30" in text
        header = (tmp_path / "factors.csv").read_text().splitlines()[0]
        assert header.split(",")[:6] == ["sequence", "pair", "factor", "strength", "method", "nrmse"]
        summary = study.summarise_factors(rows)
        assert [(e["factor"], e["strength"]) for e in summary] == [("noise", 0.0), ("noise", 0.05)]

    def test_every_studied_factor_changes_the_images(self):
        scene = paper_sequence("complex-S4T4", size=(30, 40))
        plain = render_pair(scene, 0, outputs=("image1", "image2"))
        for factor, strengths in study.FACTOR_STUDY.items():
            assert strengths[0] == 0.0 and list(strengths) == sorted(strengths), factor
            changed = render_pair(
                study.apply_strengths(scene, {factor: strengths[-1]}), 0, outputs=("image1", "image2")
            )
            assert any(not torch.equal(changed[k], plain[k]) for k in plain), factor


class TestCommand:
    def test_evaluate_factors_writes_the_report(self, tmp_path, capsys):
        out = tmp_path / "report"
        argv = ["evaluate", "--factors", "fog", "--methods", "horn-schunck", "--sequences", "S4T4"]
        assert main([*argv, "--size", "40x30", "--out", str(out), "--no-progress"]) == 0
        assert (out / "factors.md").exists() and (out / "factors.csv").exists()
        assert "studied 1 methods at 40x30" in capsys.readouterr().out
        rows = (out / "factors.csv").read_text().splitlines()
        assert len(rows) == 1 + len(study.FACTOR_STUDY["fog"])  # one pair by default

    def test_unknown_factor_is_named(self, tmp_path, capsys):
        assert main(["evaluate", "--factors", "rain", "--out", str(tmp_path / "r")]) == 2
        assert "rain" in capsys.readouterr().err
