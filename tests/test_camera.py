"""Tests of `torchflow.Intrinsics`: construction, K, projection, unprojection, scaling, pixel rays."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from torchflow import Intrinsics
from torchflow.arguments import PAPER_SIZE

CAM = Intrinsics(fx=500.0, fy=480.0, cx=320.5, cy=239.25, width=640, height=480)


class TestIntrinsics:
    def test_smoke(self):
        assert CAM.size == (480, 640)
        with pytest.raises(dataclasses.FrozenInstanceError):
            CAM.fx = 1.0

    def test_from_focal_length(self):
        # The paper's camera: 35 mm lens, 640×480; a 36 mm wide film back.
        cam = Intrinsics.from_focal_length(35.0, 36.0, size=PAPER_SIZE)
        assert cam.fx == pytest.approx(622.2222222222222, rel=1e-15) and cam.fy == cam.fx
        assert (cam.cx, cam.cy, cam.width, cam.height) == (320.0, 240.0, 640, 480)

    def test_calibration_matrix(self):
        expected = torch.tensor(
            [[500.0, 0.0, 320.5], [0.0, 480.0, 239.25], [0.0, 0.0, 1.0]], dtype=torch.float64
        )
        assert torch.equal(CAM.K, expected)

    def test_project(self, device, dtype):
        points = torch.tensor([[0.0, 0.0, 2.0], [1.0, -2.0, 4.0]], device=device, dtype=dtype)
        expected = torch.tensor([[320.5, 239.25], [445.5, -0.75]], device=device, dtype=dtype)
        torch.testing.assert_close(CAM.project(points), expected)

    def test_project_matches_the_calibration_matrix(self, device, dtype):
        gen = torch.Generator().manual_seed(1)
        points = torch.rand(5, 7, 3, generator=gen, dtype=torch.float64) + torch.tensor([-0.5, -0.5, 0.5])
        homogeneous = points @ CAM.K.T
        expected = (homogeneous[..., :2] / homogeneous[..., 2:]).to(device, dtype)
        tol = {torch.float32: 1e-4, torch.float64: 1e-9}[dtype]
        torch.testing.assert_close(CAM.project(points.to(device, dtype)), expected, rtol=0, atol=tol)

    def test_project_unproject_round_trip(self, device, dtype):
        # float32 keeps ~7 digits of u - cx (~300 px), so pixel coordinates round-trip to ~1e-4 px.
        tol = {torch.float32: 1e-4, torch.float64: 1e-9}[dtype]
        gen = torch.Generator().manual_seed(0)
        points = torch.rand(4, 6, 3, generator=gen, dtype=torch.float64) * torch.tensor([4.0, 4.0, 9.0])
        points = (points + torch.tensor([-2.0, -2.0, 0.5])).to(device, dtype)
        uv = CAM.project(points)
        assert uv.shape == (4, 6, 2)
        torch.testing.assert_close(CAM.unproject(uv, points[..., 2]), points, rtol=tol, atol=tol)
        uv = (torch.rand(10, 2, generator=gen, dtype=torch.float64) * 640).to(device, dtype)
        depth = (torch.rand(10, generator=gen, dtype=torch.float64) + 1).to(device, dtype)
        torch.testing.assert_close(CAM.project(CAM.unproject(uv, depth)), uv, rtol=0, atol=tol * 10)

    def test_pixel_rays(self, device, dtype):
        rx, ry = CAM.pixel_rays(dtype, device)
        assert (
            rx.shape == (640,) and ry.shape == (480,) and rx.dtype == dtype and rx.device.type == device.type
        )
        assert float(rx[0]) == pytest.approx((0.5 - 320.5) / 500.0) and float(ry[3]) == pytest.approx(
            -235.75 / 480
        )
        # The ray through pixel (i, j) projects to its centre (i + 0.5, j + 0.5).
        i, j = torch.tensor([0, 17, 639]), torch.tensor([0, 300, 479])
        rays = torch.stack((rx[i], ry[j], torch.ones(3, device=device, dtype=dtype)), -1)
        centres = torch.stack((i + 0.5, j + 0.5), -1).to(device, dtype)
        torch.testing.assert_close(CAM.project(rays), centres)

    def test_scaled(self):
        half = CAM.scaled((240, 320))
        assert (half.fx, half.fy, half.cx, half.cy, half.width, half.height) == (
            250.0,
            240.0,
            160.25,
            119.625,
            320,
            240,
        )
        # A point keeps its place relative to the image: u / width is unchanged.
        point = torch.tensor([0.3, -0.2, 2.0], dtype=torch.float64)
        torch.testing.assert_close(half.project(point), CAM.project(point) / 2)
        assert CAM.scaled((480, 640)) == CAM

    def test_gradcheck_project_unproject(self):
        torch.manual_seed(0)
        points = torch.rand(3, 3, dtype=torch.float64) + torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
        points.requires_grad_(True)
        assert torch.autograd.gradcheck(CAM.project, (points,))
        uv = torch.rand(3, 2, dtype=torch.float64, requires_grad=True)
        depth = torch.rand(3, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(CAM.unproject, (uv, depth))


GOOD = {"fx": 500.0, "fy": 480.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480}


class TestIntrinsicsExceptions:
    @pytest.mark.parametrize(
        "field, value",
        [
            ("fx", 0.0),
            ("fx", -1.0),
            ("fy", 0.0),
            ("fy", -500.0),
            ("fx", math.nan),
            ("fy", math.inf),
            ("cx", math.nan),
            ("cy", -math.inf),
            ("fx", "500"),
            ("width", 0),
            ("width", -640),
            ("height", 0),
            ("height", -1),
            ("width", 640.0),
            ("height", 2.5),
            ("width", True),
        ],
    )
    def test_bad_value_names_field(self, field, value):
        with pytest.raises(ValueError, match=field):
            Intrinsics(**{**GOOD, field: value})

    @pytest.mark.parametrize(
        "args, name",
        [
            ((0.0, 36.0, 640, 480), "focal_mm"),
            ((-35.0, 36.0, 640, 480), "focal_mm"),
            ((math.nan, 36.0, 640, 480), "focal_mm"),
            ((35.0, 0.0, 640, 480), "sensor_width_mm"),
            ((35.0, math.inf, 640, 480), "sensor_width_mm"),
            ((35.0, 36.0, 0, 640), "size"),
            ((35.0, 36.0, -480, 640), "size"),
            ((35.0, 36.0, 480, 0), "size"),
            ((35.0, 36.0, 480, 640.0), "size"),
        ],
    )
    def test_from_focal_length_bad_value_names_argument(self, args, name):
        with pytest.raises(ValueError, match=name):
            Intrinsics.from_focal_length(*args[:2], size=args[2:])

    @pytest.mark.parametrize("size", [(0, 640), (480, 0), (480,), 640, "480x640", (480, True)])
    def test_scaled_bad_size_names_it(self, size):
        with pytest.raises(ValueError, match="size"):
            CAM.scaled(size)

    def test_size_is_required(self):
        with pytest.raises(ValueError, match="size"):
            Intrinsics.from_focal_length(35.0, 36.0)
        with pytest.raises(ValueError, match="not size and the deprecated"):
            Intrinsics.from_focal_length(35.0, 36.0, size=(480, 640), width=640)


class TestDeprecatedSizeKeywords:
    """The former width=, height= keywords (and scaled(height, width)) work for one release, warning."""

    def test_from_focal_length_width_height(self):
        with pytest.deprecated_call(match=r"from_focal_length\(width=..., height=...\).*size=\(H, W\)"):
            old = Intrinsics.from_focal_length(35.0, 36.0, width=640, height=480)
        assert old == Intrinsics.from_focal_length(35.0, 36.0, size=(480, 640))
        with pytest.deprecated_call(), pytest.raises(ValueError, match="height"):
            Intrinsics.from_focal_length(35.0, 36.0, width=640)
        with pytest.deprecated_call(), pytest.raises(ValueError, match="height, width"):
            Intrinsics.from_focal_length(35.0, 36.0, width=640, height=0)

    def test_scaled_height_width(self):
        with pytest.deprecated_call(match=r"scaled\(height, width\)"):
            half = CAM.scaled(240, 320)
        assert half == CAM.scaled((240, 320))
        with pytest.deprecated_call(), pytest.raises(ValueError, match="height, width"):
            CAM.scaled(0, 640)

    def test_the_warning_points_at_the_caller(self):
        with pytest.deprecated_call() as record:
            Intrinsics.from_focal_length(35.0, 36.0, width=640, height=480)
        assert record[0].filename == __file__

    def test_the_new_keywords_do_not_warn(self, recwarn):
        Intrinsics.from_focal_length(35.0, 36.0, size=(480, 640)).scaled((240, 320))
        assert not [w for w in recwarn if issubclass(w.category, DeprecationWarning)]

    def test_project_unproject_shapes(self):
        with pytest.raises(ValueError, match="points"):
            CAM.project(torch.rand(4, 2))
        with pytest.raises(ValueError, match="uv"):
            CAM.unproject(torch.rand(4, 3), torch.rand(4))
        with pytest.raises(ValueError, match="depth"):
            CAM.unproject(torch.rand(4, 2), torch.rand(5))
