"""torchflow.methods' stereo registry and the OpenCV stereo matchers."""

from __future__ import annotations

import math

import pytest
import torch

import torchflow.methods as methods
from torchflow.errors import UserError
from torchflow.methods import (
    StereoMethod,
    get_stereo_method,
    register_stereo_method,
    unregister_stereo_method,
)
from torchflow.methods.opencv_stereo import num_disparities

SHIFT = 6  # px: the right image is the left one moved 6 px to the left, so the disparity is 6


def textured_pair(height: int = 48, width: int = 128) -> tuple[torch.Tensor, torch.Tensor]:
    """(left, right) (3, H, W): noise smoothed over 2 x 2 px, the right image the left one moved left."""
    generator = torch.Generator().manual_seed(1)
    noise = torch.rand(1, 1, height + 1, width + SHIFT + 1, generator=generator)
    wide = torch.nn.functional.avg_pool2d(noise, 2, stride=1)[0, 0]
    left, right = wide[:, :width], wide[:, SHIFT : SHIFT + width]
    return left.expand(3, -1, -1).clone(), right.expand(3, -1, -1).clone()


class TestStereoRegistry:
    def test_built_ins_listed(self):
        assert {"sgbm", "bm"} <= set(methods.available_stereo_methods())

    def test_register_call_unregister(self):
        left = torch.rand(3, 5, 7)
        method = register_stereo_method(
            "flat-test", lambda a, b: torch.full(a.shape[1:], 2.0, dtype=torch.float64)
        )
        try:
            assert isinstance(method, StereoMethod) and get_stereo_method("flat-test") is method
            disparity = method(left, left)
            assert disparity.shape == (5, 7) and disparity.dtype == torch.float32
            with pytest.raises(UserError, match="already registered"):
                register_stereo_method("flat-test", lambda a, b: None)
        finally:
            unregister_stereo_method("flat-test")
        with pytest.raises(UserError, match="unknown stereo method 'flat-test'"):
            get_stereo_method("flat-test")

    def test_decorator_and_batch_dim(self):
        @register_stereo_method("batched-test")
        def batched(left, right):
            return torch.zeros(1, 1, *left.shape[1:])

        try:
            assert get_stereo_method("batched-test")(torch.rand(3, 4, 4), torch.rand(3, 4, 4)).shape == (4, 4)
        finally:
            unregister_stereo_method("batched-test")

    def test_bad_results(self):
        image = torch.rand(3, 4, 6)
        with pytest.raises(UserError, match="returned None"):
            StereoMethod("none", lambda a, b: None)(image, image)
        with pytest.raises(UserError, match=r"shape \(4, 5\)"):
            StereoMethod("wrong", lambda a, b: torch.zeros(4, 5))(image, image)
        with pytest.raises(UserError, match="one shape"):
            StereoMethod("ok", lambda a, b: torch.zeros(4, 6))(image, torch.rand(3, 4, 5))

    def test_bad_names(self):
        with pytest.raises(UserError, match="letters"):
            register_stereo_method("a,b", lambda a, b: None)
        with pytest.raises(UserError, match="callable"):
            register_stereo_method("not-callable", 3)

    def test_import_by_path(self, tmp_path, monkeypatch):
        (tmp_path / "my_stereo.py").write_text(
            "import torch\n\ndef match(left, right):\n    return torch.full(left.shape[1:], 3.0)\n"
        )
        monkeypatch.chdir(tmp_path)
        method = get_stereo_method("my_stereo:match")
        assert method.name == "my_stereo:match"
        assert float(method(torch.rand(3, 2, 2), torch.rand(3, 2, 2))[0, 0]) == 3.0
        with pytest.raises(UserError, match="cannot import"):
            get_stereo_method("my_stereo:missing")


class TestNumDisparities:
    @pytest.mark.parametrize(("width", "expected"), [(8, 16), (96, 16), (640, 112), (4000, 256)])
    def test_values(self, width, expected):
        assert num_disparities(width) == expected


@pytest.mark.parametrize("name", ["sgbm", "bm"])
class TestOpenCVStereo:
    def test_recovers_a_shift(self, name):
        pytest.importorskip("cv2")
        left, right = textured_pair()
        disparity = get_stereo_method(name)(left, right)
        assert disparity.shape == left.shape[1:] and disparity.dtype == torch.float32
        inner = disparity[8:-8, num_disparities(left.shape[-1]) + 8 : -8]
        matched = inner[torch.isfinite(inner)]
        assert matched.numel() > 0.5 * inner.numel()
        assert (matched - SHIFT).abs().median() < 0.5

    def test_no_match_is_nan(self, name):
        pytest.importorskip("cv2")
        flat = torch.full((3, 32, 64), 0.5)
        disparity = get_stereo_method(name)(flat, flat)
        assert not (disparity < 0).any()
        assert math.isnan(float(disparity[:, :16].max()))  # no right pixel left of the search range
