"""torchflow.evaluation.metrics (KITTI 2015 D1, D2, Fl, SF) on hand-made cases, outliers counted."""

from __future__ import annotations

import math

import pytest
import torch

import torchflow
from torchflow.errors import UserError
from torchflow.evaluation.metrics import (
    SCENE_FLOW_METRIC_KEYS,
    d1,
    d2,
    disparity_error_map,
    fl,
    scene_flow_masks,
    scene_flow_metrics,
    sf,
    warp_disparity,
)


class TestDisparityErrorMap:
    def test_values(self, device):
        pred = torch.tensor([[1.0, math.nan, -1.0, math.inf]], device=device)
        gt = torch.tensor([[3.0, 3.0, 3.0, math.nan]], device=device)
        error = disparity_error_map(pred, gt)
        assert error.shape == (1, 1, 4)
        assert error[0, 0, 0] == 2.0 and error[0, 0, 1] == math.inf and error[0, 0, 2] == math.inf
        assert math.isnan(error[0, 0, 3])

    def test_shape_mismatch(self):
        with pytest.raises(UserError, match="same shape"):
            disparity_error_map(torch.zeros(2, 2), torch.zeros(2, 3))


class TestD1:
    def test_both_thresholds(self, device, dtype):
        # gt 100: error 4 (> 3 px, 4 % <= 5 %) inlier; error 6 (6 %) outlier
        # gt 10: error 3.5 (> 3 px, 35 %) outlier; error 2.9 inlier
        gt = torch.tensor([[100.0, 100.0, 10.0, 10.0]], dtype=dtype, device=device)
        pred = torch.tensor([[104.0, 106.0, 13.5, 12.9]], dtype=dtype, device=device)
        assert float(d1(pred, gt)) == 50.0

    def test_invalid_predictions_are_outliers(self, device):
        gt = torch.full((2, 2), 20.0, device=device)
        pred = torch.tensor([[20.0, math.nan], [-1.0, 20.0]], device=device)
        assert float(d1(pred, gt)) == 50.0

    def test_mask_and_nan_truth(self, device):
        gt = torch.tensor([[10.0, math.nan], [10.0, 10.0]], device=device)
        pred = torch.tensor([[30.0, 0.0], [10.0, 10.0]], device=device)
        valid = torch.tensor([[True, True], [True, False]], device=device)
        assert float(d1(pred, gt, valid)) == 50.0  # (0, 1) has NaN truth, (1, 1) is masked out
        assert math.isclose(float(d1(pred, gt)), 100 / 3)

    def test_empty_selection_is_nan(self, device):
        gt = torch.ones(2, 2, device=device)
        assert math.isnan(d1(gt, gt, torch.zeros(2, 2, dtype=torch.bool, device=device)))

    def test_batch_pools(self, device):
        gt = torch.full((2, 1, 2), 10.0, device=device)
        pred = gt.clone()
        pred[1, 0, 0] = 50.0
        assert float(d1(pred, gt)) == 25.0

    def test_d2_is_the_same_rule(self, device):
        gt = torch.tensor([[10.0, 10.0]], device=device)
        assert float(d2(torch.tensor([[10.0, 20.0]], device=device), gt)) == 50.0

    def test_bad_mask_shape(self):
        with pytest.raises(UserError, match="valid"):
            d1(torch.ones(2, 2), torch.ones(2, 2), torch.ones(3, 2, dtype=torch.bool))


class TestFl:
    def test_counts(self, device):
        gt = torch.zeros(2, 1, 4, device=device)
        gt[0, 0, 3] = 100.0
        pred = gt.clone()
        pred[0, 0, 0] = 4.0  # 4 px on a still pixel: outlier
        pred[1, 0, 1] = 2.0  # 2 px: inlier
        pred[0, 0, 3] = 104.0  # 4 px, 4 % of 100: inlier
        pred[0, 0, 2] = math.nan  # not finite: outlier
        assert float(fl(pred, gt)) == 50.0

    def test_matches_fl_all(self, device):
        from torchflow.evaluation.metrics import fl_all

        gt = torch.randn(2, 5, 6, device=device) * 10
        pred = gt + torch.randn(2, 5, 6, device=device) * 4
        assert math.isclose(float(fl(pred, gt)), float(fl_all(pred, gt)), rel_tol=1e-6)


class TestSf:
    def test_any_of_three(self, device):
        gt_d = torch.full((1, 4), 10.0, device=device)
        gt_d2 = torch.full((1, 4), 8.0, device=device)
        gt_f = torch.zeros(2, 1, 4, device=device)
        d, d_next, f = gt_d.clone(), gt_d2.clone(), gt_f.clone()
        d[0, 0] = 20.0  # a D1 outlier at pixel 0
        d_next[0, 1] = 20.0  # a D2 outlier at pixel 1
        f[1, 0, 1] = 5.0  # and an Fl outlier at pixel 1 too
        assert float(sf(d, d_next, f, gt_d, gt_d2, gt_f)) == 50.0

    def test_scored_where_all_truths_exist(self, device):
        gt_d = torch.tensor([[10.0, 10.0, math.nan]], device=device)
        gt_d2 = torch.tensor([[10.0, math.nan, 10.0]], device=device)
        gt_f = torch.zeros(2, 1, 3, device=device)
        pred = torch.full((1, 3), 30.0, device=device)
        assert float(sf(pred, pred, gt_f, gt_d, gt_d2, gt_f)) == 100.0  # only pixel 0 scored
        only = torch.tensor([[False, True, True]], device=device)
        assert math.isnan(sf(pred, pred, gt_f, gt_d, gt_d2, gt_f, only))


def truth(height: int = 2, width: int = 3) -> dict:
    """A pair's stereo truth: disparity 10 at t, 8 at t + 1, still flow; every pixel valid."""
    return {
        "disparity": torch.full((height, width), 10.0),
        "disparity_next": torch.full((height, width), 8.0),
        "disparity_valid": torch.ones(height, width, dtype=torch.bool),
        "flow": torch.zeros(2, height, width),
        "valid": torch.ones(height, width, dtype=torch.bool),
    }


class TestSceneFlowMasks:
    def test_all_and_noc(self):
        pair = truth()
        pair["disparity"][0, 0] = math.nan  # sky
        pair["disparity_valid"][0, 0] = pair["disparity_valid"][0, 1] = False  # (0, 1) hidden from the right
        pair["valid"][1, 2] = False  # occluded at t + 1
        pair["flow"][:, 1, 2] = math.nan
        pair["flow_all"] = torch.zeros(2, 2, 3)
        masks = scene_flow_masks(pair)
        assert int(masks["d1_all"].sum()) == 5 and int(masks["d1_noc"].sum()) == 4
        assert int(masks["d2_all"].sum()) == 6 and int(masks["d2_noc"].sum()) == 3
        assert int(masks["fl_all"].sum()) == 6 and int(masks["fl_noc"].sum()) == 5
        assert int(masks["sf_all"].sum()) == 5 and int(masks["sf_noc"].sum()) == 3

    def test_missing_key(self):
        pair = truth()
        del pair["disparity_next"]
        with pytest.raises(UserError, match="disparity_next"):
            scene_flow_masks(pair)


class TestSceneFlowMetrics:
    def test_keys_and_counts(self):
        pair = truth(2, 2)
        pair["disparity_valid"][0, 0] = False
        d, d_next = torch.full((2, 2), 10.0), torch.full((2, 2), 8.0)
        d[0, 0] = 50.0  # an outlier only in "all" (hidden from the right camera)
        d_next[1, 1] = math.nan  # an outlier in both
        result = scene_flow_metrics(d, d_next, torch.zeros(2, 2, 2), pair)
        assert tuple(result) == SCENE_FLOW_METRIC_KEYS
        assert result["d1_all"] == 25.0 and result["d1_noc"] == 0.0
        assert result["d2_all"] == 25.0 and math.isclose(result["d2_noc"], 100 / 3)
        assert result["fl_all"] == result["fl_noc"] == 0.0
        assert result["sf_all"] == 50.0 and math.isclose(result["sf_noc"], 100 / 3)

    def test_reexported(self):
        assert torchflow.metrics.scene_flow_metrics is scene_flow_metrics


class TestWarpDisparity:
    def test_integer_and_half_pixel_shift(self):
        disparity_next = torch.arange(12.0).view(3, 4)
        flow = torch.zeros(2, 3, 4)
        flow[0] = 1.0
        warped = warp_disparity(disparity_next, flow)
        assert torch.equal(warped[:, :3], disparity_next[:, 1:])
        assert torch.isnan(warped[:, 3]).all()  # leaves the image
        flow[0], flow[1] = 0.5, 0.0
        assert torch.allclose(warp_disparity(disparity_next, flow)[:, :3], disparity_next[:, :3] + 0.5)

    def test_invalid_neighbours_and_flow(self):
        disparity_next = torch.ones(2, 2)
        disparity_next[0, 1] = -1.0
        flow = torch.zeros(2, 2, 2)
        flow[:, 1, 1] = math.nan
        warped = warp_disparity(disparity_next, flow)
        assert warped[0, 0] == 1.0 and torch.isnan(warped[0, 1]) and torch.isnan(warped[1, 1])

    def test_shapes(self):
        with pytest.raises(UserError, match="disparity_next"):
            warp_disparity(torch.ones(2, 2), torch.zeros(2, 3, 3))
