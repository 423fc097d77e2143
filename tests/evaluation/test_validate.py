"""Back-warping and NRMSE."""

from __future__ import annotations

import math

import pytest
import torch

from torchflow.evaluation.validate import backward_warp, nrmse


def smooth_image(height=40, width=50):
    y, x = torch.meshgrid(
        torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64), indexing="ij"
    )
    return torch.stack(
        (
            0.5 + 0.4 * torch.sin(x / 7.0) * torch.cos(y / 9.0),
            0.5 + 0.3 * torch.cos(x / 5.0 + y / 11.0),
            0.4 + 0.1 * x / width,
        )
    ).float()


class TestBackwardWarp:
    def test_zero_flow_reproduces_the_image_exactly(self):
        image = torch.rand(3, 24, 31)
        warped, mask = backward_warp(image, torch.zeros(2, 24, 31))
        assert torch.equal(warped, image) and bool(mask.all())

    def test_integer_shift_is_exact(self):
        image = torch.rand(3, 20, 30)
        flow = torch.zeros(2, 20, 30)
        flow[0], flow[1] = 2.0, -1.0
        warped, mask = backward_warp(image, flow)
        assert torch.equal(warped[:, 1:, :-2], image[:, :-1, 2:])
        assert not bool(mask[:, -2:].any()) and not bool(mask[0].any()) and bool(mask[1:, :-2].all())

    def test_subpixel_translation_warps_back_within_interpolation_error(self):
        # image2(p) = image1(p - d): frame t+1 is frame t moved by d, so the forward flow is d everywhere.
        d = (0.37, -0.61)
        height, width = 40, 50
        y, x = torch.meshgrid(
            torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64), indexing="ij"
        )

        def pattern(xx, yy):
            return torch.stack(
                (
                    0.5 + 0.4 * torch.sin(xx / 7.0) * torch.cos(yy / 9.0),
                    0.5 + 0.3 * torch.cos(xx / 5.0 + yy / 11.0),
                )
            )

        image1 = pattern(x, y).float()
        image2 = pattern(x - d[0], y - d[1]).float()
        flow = torch.stack((torch.full((height, width), d[0]), torch.full((height, width), d[1])))
        warped, mask = backward_warp(image2, flow)
        err = (warped - image1)[:, mask].abs().max()
        # bilinear error <= h^2/8 · max|f''| with max|f''| ~ 0.4/25 + ... ~ 0.03 per unit spacing
        assert float(err) < 5e-3
        assert nrmse(image1, warped, mask) < 2e-3

    def test_invalid_flow_is_masked(self):
        image = smooth_image()
        flow = torch.zeros(2, 40, 50)
        flow[:, 5, 5] = float("nan")
        valid = torch.ones(40, 50, dtype=torch.bool)
        valid[7, 7] = False
        warped, mask = backward_warp(image, flow, valid)
        assert not mask[5, 5] and not mask[7, 7] and mask.sum() == 40 * 50 - 2
        assert torch.isfinite(warped).all()

    def test_batched(self):
        image = torch.rand(2, 3, 10, 12)
        flow = torch.rand(2, 2, 10, 12)
        warped, mask = backward_warp(image, flow)
        for b in range(2):
            w, m = backward_warp(image[b], flow[b])
            assert torch.equal(w, warped[b]) and torch.equal(m, mask[b])

    def test_bad_shapes(self):
        with pytest.raises(ValueError, match="flow"):
            backward_warp(torch.rand(3, 10, 12), torch.rand(3, 10, 12))
        with pytest.raises(ValueError, match="size"):
            backward_warp(torch.rand(3, 10, 12), torch.rand(2, 10, 11))


class TestNrmse:
    def test_hand_computed(self):
        a = torch.tensor([[[0.0, 1.0], [0.5, 0.25]]])
        b = torch.tensor([[[0.1, 0.9], [0.5, 0.0]]])
        mask = torch.tensor([[True, True], [True, False]])
        # errors over the mask: 0.1, 0.1, 0 -> rmse sqrt(0.02 / 3); range of a over the mask = 1
        assert nrmse(a, b, mask) == pytest.approx(math.sqrt(0.02 / 3))

    def test_empty_or_constant(self):
        a = torch.ones(1, 2, 2)
        assert math.isnan(nrmse(a, a, torch.zeros(2, 2, dtype=torch.bool)))
        assert math.isnan(nrmse(a, a, torch.ones(2, 2, dtype=torch.bool)))

    def test_shape_mismatch(self):
        with pytest.raises(ValueError, match="disagree"):
            nrmse(torch.rand(3, 4, 4), torch.rand(3, 4, 5), torch.ones(4, 4, dtype=torch.bool))
