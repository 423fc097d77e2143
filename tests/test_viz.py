"""The Middlebury flow colour wheel."""

from __future__ import annotations

import pytest
import torch

from torchflow.viz import color_wheel, color_wheel_legend, flow_to_color


def colour_of(u, v, max_flow=1.0):
    flow = torch.tensor([u, v], dtype=torch.float32).view(2, 1, 1)
    return flow_to_color(flow, max_flow=max_flow)[:, 0, 0].tolist()


class TestFlowToColor:
    def test_wheel_has_55_colours_starting_red(self):
        wheel = color_wheel()
        assert wheel.shape == (55, 3)
        assert wheel[0].tolist() == [1.0, 0.0, 0.0]

    def test_axis_directions_get_the_wheel_colours(self):
        # Baker et al.'s coding: right red, down yellow, left cyan, up blue-violet.
        assert colour_of(1.0, 0.0) == [255, 0, 43]
        assert colour_of(0.0, 1.0) == [255, 230, 0]
        assert colour_of(-1.0, 0.0) == [0, 209, 255]
        assert colour_of(0.0, -1.0) == [88, 0, 255]

    def test_zero_is_white_and_saturation_grows_with_magnitude(self):
        assert colour_of(0.0, 0.0) == [255, 255, 255]
        half = colour_of(0.5, 0.0)
        assert half[0] == 255 and 0 < half[1] < 255
        beyond = colour_of(2.0, 0.0)  # past max_flow: the wheel colour darkened by 25 %
        assert beyond == [191, 0, 32]

    def test_negative_zero_and_nan_do_not_crash(self):
        assert colour_of(-0.0, -0.0) == [255, 255, 255]
        assert colour_of(1.0, -0.0) == colour_of(1.0, 0.0)
        assert colour_of(-1.0, -0.0) == colour_of(-1.0, 0.0)
        assert colour_of(float("nan"), 0.0) == [0, 0, 0]
        assert colour_of(float("inf"), 1.0) == [0, 0, 0]

    def test_valid_mask_and_batch(self):
        flow = torch.randn(2, 2, 8, 9)
        valid = torch.rand(2, 8, 9) > 0.3
        batched = flow_to_color(flow, max_flow=2.0, valid=valid)
        assert batched.shape == (2, 3, 8, 9) and batched.dtype == torch.uint8
        for b in range(2):
            assert torch.equal(batched[b], flow_to_color(flow[b], max_flow=2.0, valid=valid[b]))
        assert (batched.permute(0, 2, 3, 1)[~valid] == 0).all()

    def test_default_max_is_the_largest_valid_magnitude(self):
        flow = torch.zeros(2, 1, 3)
        flow[0, 0, 0], flow[0, 0, 1], flow[0, 0, 2] = 3.0, 1.5, float("nan")
        colours = flow_to_color(flow)
        assert colours[:, 0, 0].tolist() == [255, 0, 43]

    def test_legend(self):
        legend = color_wheel_legend(51)
        assert legend.shape == (3, 51, 51)
        assert legend[:, 25, 25].tolist() == [255, 255, 255]
        assert legend[:, 0, 0].tolist() == [0, 0, 0]

    def test_bad_input(self):
        with pytest.raises(ValueError, match="flow"):
            flow_to_color(torch.zeros(3, 4, 4))
        with pytest.raises(ValueError, match="max_flow"):
            flow_to_color(torch.zeros(2, 4, 4), max_flow=0.0)


class TestFloat32EqualsFloat64:
    """float32 flow is coloured in float32 with float64 for the pixels near a rounding boundary: the uint8
    result must be that of float64 flow, which is coloured in float64 throughout."""

    @pytest.mark.parametrize("scale", [1e-3, 1.0, 37.0, 1e4])
    @pytest.mark.parametrize("max_flow", [None, 2.0])
    def test_random_flow(self, scale, max_flow):
        generator = torch.Generator().manual_seed(0)
        flow = torch.randn(2, 2, 96, 128, generator=generator) * scale
        valid = torch.rand(2, 96, 128, generator=generator) > 0.1
        expected = flow_to_color(flow.double(), max_flow=max_flow, valid=valid)
        assert torch.equal(flow_to_color(flow, max_flow=max_flow, valid=valid), expected)

    def test_exact_ties_signed_zeros_and_non_finite_values(self):
        generator = torch.Generator().manual_seed(1)
        flow = torch.randint(-8, 9, (2, 64, 80), generator=generator).float() / 2  # many exact ties
        flow[:, :, ::7] = -0.0
        flow[0, ::5] = float("nan")
        flow[1, ::9] = float("inf")
        for max_flow in (None, 1.0, 4.0):
            expected = flow_to_color(flow.double(), max_flow=max_flow)
            assert torch.equal(flow_to_color(flow, max_flow=max_flow), expected)
            assert torch.equal(flow_to_color(flow.half(), max_flow=max_flow), expected)

    def test_magnitudes_and_max_flow_outside_float32(self):
        flow = torch.randn(2, 16, 16, generator=torch.Generator().manual_seed(2))
        for values, max_flow in ((flow * 1e38, None), (flow, 1e-39), (flow, 1e39)):
            expected = flow_to_color(values.double(), max_flow=max_flow)
            assert torch.equal(flow_to_color(values, max_flow=max_flow), expected)

    def test_stored_channel_last(self):
        colours = flow_to_color(torch.randn(2, 8, 9))
        assert colours.shape == (3, 8, 9) and colours.permute(1, 2, 0).is_contiguous()
