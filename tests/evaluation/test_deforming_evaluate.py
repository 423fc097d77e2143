"""`evaluate` on a deforming scene: Spring's rigid and non-rigid subsets split by the rendered `nonrigid`."""

from __future__ import annotations

import math
from dataclasses import replace

import torch

from tests.truth.test_deforming import deforming_scene
from torchflow.evaluation import evaluate
from torchflow.evaluation.metrics.spring import spring_metrics
from torchflow.evaluation.spring_report import spring_markdown
from torchflow.methods import Method
from torchflow.scene.textures import Texture
from torchflow.truth import render_pair

TEXTURES = {0: Texture(torch.rand(3, 32, 32, generator=torch.Generator().manual_seed(2)), (1.0, 1.0))}


def zero_flow(image1, image2):
    return torch.zeros(2, *image1.shape[1:])


def test_rigid_and_nonrigid_pixels_are_scored_apart():
    scene = replace(deforming_scene(), textures=TEXTURES, name="deforming")
    rows = evaluate.evaluate(
        [Method("zero", zero_flow)], scenes=[scene], pairs_per_sequence=1, progress=False
    )
    pair = render_pair(scene, 0, outputs=("flow_all", "mask", "nonrigid"))
    assert bool(pair["nonrigid"].any()) and not bool(pair["nonrigid"].all())
    want = spring_metrics(
        torch.zeros(2, 48, 64), pair["flow_all"], mask=pair["mask"], nonrigid=pair["nonrigid"]
    )
    row = rows[0]
    for key in ("epe_rigid", "epe_nonrigid", "fl_all_nonrigid", "fraction_nonrigid"):
        assert math.isclose(row[key], want[key], rel_tol=1e-6), key
    assert 0 < row["fraction_nonrigid"] < 1
    assert "non-rigid = the pixels whose visible surface deforms" in spring_markdown(rows, "one pair")
