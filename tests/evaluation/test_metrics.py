"""torchflow.evaluation.metrics against hand-computed values and kornia.metrics.aepe."""

from __future__ import annotations

import math

import kornia.metrics
import pytest
import torch

from torchflow.evaluation.metrics import (
    FLOW_METRIC_KEYS,
    aae,
    angular_error_map,
    endpoint_error_map,
    epe,
    fl_all,
    flow_metrics,
    occlusion_boundary,
    region_masks,
)
from torchflow.truth.flow import MASK_LEAVES, MASK_OCCLUDED, MASK_SKY, MASK_VALID


def constant(u: float, v: float, height: int = 3, width: int = 4, dtype=torch.float32, device="cpu"):
    return torch.tensor([u, v], dtype=dtype, device=device).view(2, 1, 1).expand(2, height, width).clone()


class TestEpe:
    def test_hand_computed(self, device, dtype):
        assert float(epe(constant(3, 4, dtype=dtype, device=device), constant(0, 0, device=device))) == 5.0

    def test_mask_selects(self, device):
        pred, gt = torch.zeros(2, 2, 2, device=device), torch.zeros(2, 2, 2, device=device)
        pred[0, 0, 0] = 2.0  # error 2 at (0, 0), 0 elsewhere
        valid = torch.tensor([[True, True], [False, False]], device=device)
        assert float(epe(pred, gt, valid)) == 1.0
        assert float(epe(pred, gt)) == 0.5

    def test_against_kornia(self, device):
        pred, gt = torch.randn(2, 2, 5, 7, device=device), torch.randn(2, 2, 5, 7, device=device)
        expected = kornia.metrics.aepe(pred.permute(0, 2, 3, 1), gt.permute(0, 2, 3, 1))
        torch.testing.assert_close(epe(pred, gt), expected)
        valid = torch.rand(2, 5, 7, device=device) > 0.4
        per_pixel = kornia.metrics.aepe(pred.permute(0, 2, 3, 1), gt.permute(0, 2, 3, 1), reduction="none")
        torch.testing.assert_close(epe(pred, gt, valid), per_pixel[valid].mean())

    def test_nan_ground_truth_is_ignored(self):
        gt = constant(1, 0)
        gt[:, 0, 0] = math.nan
        assert float(epe(constant(1, 0), gt)) == 0.0

    def test_empty_gives_nan(self):
        assert math.isnan(float(epe(constant(1, 0), constant(0, 0), torch.zeros(3, 4, dtype=torch.bool))))

    def test_shapes_checked(self):
        with pytest.raises(ValueError, match="pred and gt"):
            epe(torch.zeros(2, 3, 4), torch.zeros(2, 3, 5))
        with pytest.raises(ValueError, match="pred must be"):
            epe(torch.zeros(3, 3, 4), torch.zeros(3, 3, 4))
        with pytest.raises(ValueError, match="valid must be"):
            epe(torch.zeros(2, 3, 4), torch.zeros(2, 3, 4), torch.ones(4, 3, dtype=torch.bool))


class TestAae:
    def test_hand_computed(self, device, dtype):
        # (0, 0, 1) against (1, 0, 1): 45 degrees
        assert float(
            aae(constant(0, 0, dtype=dtype, device=device), constant(1, 0, dtype=dtype, device=device))
        ) == (pytest.approx(45.0))
        # (1, 0, 1) against (0, 1, 1): cos = 1 / 2 -> 60 degrees
        assert float(aae(constant(1, 0, dtype=dtype), constant(0, 1, dtype=dtype))) == pytest.approx(60.0)

    def test_identical_is_zero_not_nan(self):
        flow = constant(123.456, -78.9)  # cosine rounds above 1 without the clamp
        assert float(aae(flow, flow.clone())) == pytest.approx(0.0, abs=1e-2)

    def test_empty_gives_nan(self):
        assert math.isnan(float(aae(constant(1, 0), constant(0, 0), torch.zeros(3, 4, dtype=torch.bool))))


class TestFlAll:
    def test_hand_computed(self):
        gt = torch.zeros(2, 1, 4)
        gt[0] = torch.tensor([0.0, 10.0, 100.0, 100.0])
        pred = gt.clone()
        pred[0] += torch.tensor([3.5, 2.9, 4.9, 5.1])  # > 3 and > 5 %: pixel 0 and pixel 3 only
        assert float(fl_all(pred, gt)) == 50.0

    def test_empty_gives_nan(self):
        assert math.isnan(float(fl_all(constant(1, 0), constant(0, 0), torch.zeros(3, 4, dtype=torch.bool))))


NON_FINITE = (math.nan, math.inf, -math.inf)


class TestNonFinitePredictions:
    """A NaN or infinite prediction is an error: EPE and AAE +inf, an outlier for Fl (module docstring)."""

    @pytest.mark.parametrize("bad", NON_FINITE)
    def test_all_bad_scores_worst(self, device, bad):
        pred, gt = torch.full((2, 3, 4), bad, device=device), constant(1, 0, device=device)
        assert float(epe(pred, gt)) == math.inf
        assert float(aae(pred, gt)) == math.inf
        assert float(fl_all(pred, gt)) == 100.0

    @pytest.mark.parametrize("channel", [0, 1])
    def test_one_bad_pixel(self, channel):
        gt = constant(1, 0)
        pred = gt.clone()
        pred[channel, 0, 0] = math.nan  # one component is enough
        assert float(fl_all(pred, gt)) == pytest.approx(100.0 / 12)  # 1 outlier of 12, the rest exact
        assert float(epe(pred, gt)) == math.inf and float(aae(pred, gt)) == math.inf

    def test_outside_the_selection_not_scored(self):
        gt, pred = constant(1, 0), constant(1, 0)
        pred[:, 0, 0] = math.nan
        valid = torch.ones(3, 4, dtype=torch.bool)
        valid[0, 0] = False
        assert float(epe(pred, gt, valid)) == 0.0 and float(aae(pred, gt, valid)) == pytest.approx(0.0)
        assert float(fl_all(pred, gt, valid)) == 0.0

    def test_nan_ground_truth_still_not_scored(self):
        gt, pred = constant(1, 0), constant(1, 0)
        gt[:, 0, 0], pred[:, 0, 0] = math.nan, math.nan
        assert float(epe(pred, gt)) == 0.0 and float(fl_all(pred, gt)) == 0.0

    def test_error_maps(self):
        gt, pred = constant(0, 0), constant(3, 4)
        pred[1, 0, 0], gt[0, 2, 3] = math.inf, math.nan
        for error_map in (endpoint_error_map, angular_error_map):
            errors = error_map(pred, gt)[0]
            assert errors[0, 0] == math.inf and math.isnan(errors[2, 3])
            assert torch.isfinite(errors).sum() == 10
        assert float(endpoint_error_map(pred, gt)[0, 1, 1]) == 5.0

    def test_regions(self):
        # 1 × 4 strip: static pixels exact, the moving object's pixels NaN
        gt = torch.zeros(2, 1, 4)
        pred = gt.clone()
        pred[:, 0, 2:] = math.nan
        object_id = torch.tensor([[0, 0, 1, 1]])
        result = flow_metrics(pred, gt, torch.ones(1, 4, dtype=torch.bool), object_id, moving_ids=(1,))
        assert result["epe_static"] == 0.0 and result["fl_all_static"] == 0.0
        assert result["epe_moving"] == math.inf and result["aae_moving"] == math.inf
        assert result["fl_all_moving"] == 100.0 and result["fl_all"] == 50.0 and result["epe"] == math.inf


class TestRegions:
    def test_occlusion_boundary_dilation(self):
        mask = torch.full((7, 7), MASK_VALID, dtype=torch.uint8)
        mask[3, 3] = MASK_OCCLUDED
        near = occlusion_boundary(mask, radius=1)
        assert int(near.sum()) == 9 and bool(near[2:5, 2:5].all())
        mask[0, 6] = MASK_LEAVES
        assert int(occlusion_boundary(mask, radius=2).sum()) == 25 + 9 - 4  # 3×3 corner, 4 shared
        mask[:] = MASK_SKY
        assert not occlusion_boundary(mask, radius=2).any()

    def test_occlusion_boundary_batched_and_checked(self):
        mask = torch.zeros(2, 5, 5, dtype=torch.uint8)
        mask[1, 0, 0] = MASK_OCCLUDED
        near = occlusion_boundary(mask, radius=1)
        assert near.shape == (2, 5, 5) and not near[0].any() and int(near[1].sum()) == 4
        with pytest.raises(ValueError, match="radius"):
            occlusion_boundary(mask, radius=-1)

    def test_region_masks(self):
        valid = torch.tensor([[True, True, True, False]])
        object_id = torch.tensor([[0, 1, 2, 1]])
        regions = region_masks(valid, object_id, moving_ids=(1,))
        assert regions["moving"].tolist() == [[False, True, False, False]]
        assert regions["static"].tolist() == [[True, False, True, False]]
        assert regions["occlusion_boundary"] is None


class TestFlowMetrics:
    def test_regions_hand_computed(self):
        # 1 × 6 strip: pixels 0-2 static (error 1), 3-4 moving (error 6 on |gt| 100), 5 occluded
        gt = torch.zeros(2, 1, 6)
        gt[0, 0, 3:5] = 100.0
        pred = gt.clone()
        pred[0, 0, :3] += 1.0
        pred[1, 0, 3:5] += 6.0
        mask = torch.tensor([[0, 0, 0, 0, 0, MASK_OCCLUDED]], dtype=torch.uint8)
        valid = mask == 0
        object_id = torch.tensor([[0, 0, 0, 5, 5, 5]])
        result = flow_metrics(pred, gt, valid, object_id, moving_ids=(5,), mask=mask, radius=1)
        assert result["epe"] == pytest.approx((3 * 1 + 2 * 6) / 5)
        assert result["epe_static"] == pytest.approx(1.0)
        assert result["epe_moving"] == pytest.approx(6.0)
        assert result["epe_occlusion_boundary"] == pytest.approx(6.0)  # pixel 4 only
        assert result["fl_all"] == pytest.approx(40.0)  # 6 px > 3 px and > 5 % of 100: the moving pixels
        assert result["fraction_moving"] == pytest.approx(0.4)
        assert result["aae_static"] == pytest.approx(45.0)

    def test_missing_inputs_give_nan(self):
        result = flow_metrics(constant(1, 0), constant(0, 0), torch.ones(3, 4, dtype=torch.bool))
        assert result["epe"] == 1.0
        for key in ("epe_moving", "aae_static", "fl_all_occlusion_boundary", "fraction_moving"):
            assert math.isnan(result[key])

    def test_keys(self):
        result = flow_metrics(constant(1, 0), constant(0, 0), torch.ones(3, 4, dtype=torch.bool))
        assert tuple(result) == FLOW_METRIC_KEYS

    def test_no_moving_pixels_is_nan(self):
        result = flow_metrics(
            constant(1, 0), constant(0, 0), torch.ones(3, 4, dtype=torch.bool), torch.zeros(3, 4).long(), (1,)
        )
        assert math.isnan(result["epe_moving"]) and result["epe_static"] == 1.0
