"""Motion blur: the sample-count rule, the shutter's displacement and the blurred image, against closed
forms."""

from __future__ import annotations

import math

import pytest
import torch

from torchflow import Intrinsics
from torchflow.errors import UserError
from torchflow.render import render_image
from torchflow.render.motion_blur import (
    DEFAULT_SHUTTER,
    blur_samples,
    motion_blurred_image,
    shutter_displacement,
)
from torchflow.scene import primitives
from torchflow.scene.factors import Factors, MotionBlur
from torchflow.scene.presets import paper_sequence
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.textures import Texture
from torchflow.scene.trajectory import ConstantVelocity, OnboardCamera
from torchflow.truth import render_pair
from torchflow.view import FrameView

CAM = Intrinsics(fx=150.0, fy=150.0, cx=80.0, cy=60.0, width=160, height=120)
FPS = 10.0
DEPTH = 7.5  # m from the camera to the plane: 20 px a metre
PERIOD = 2.0  # m, the texture's sinusoid: 40 px in the image, four periods across it


def sinusoid_plane_scene(speed: float, shutter: float, depth: float = DEPTH, **blur) -> Scene:
    """A fronto-parallel plane filling the view, textured 0.5 + 0.3 sin(2π x / PERIOD) along the image's
    x axis, moving at `speed` m/s along the world y axis (the image's −x); the camera stands still."""
    plane = primitives.grid((depth, 10.0, -5.0), (0.0, -20.0, 0.0), (0.0, 0.0, 10.0), 4, 2)
    columns = torch.arange(256, dtype=torch.float64) + 0.5
    row = (0.5 + 0.3 * torch.sin(2 * math.pi * columns / 256)).float()
    texture = Texture(row.expand(3, 4, 256).contiguous(), (PERIOD, 10.0))
    trajectory = ConstantVelocity((0.0, 0.0, 0.0), (0.0, speed, 0.0))
    return Scene(
        (SceneObject("plane", plane, 0, trajectory),),
        CameraRig(CAM, OnboardCamera(start=(0.0, 0.0, 0.0))),
        num_frames=2,
        fps=FPS,
        textures={0: texture},
        factors=Factors(motion_blur=MotionBlur(shutter, **blur)),
    )


def speed_for(displacement_px: float, shutter: float) -> float:
    """The plane speed (m/s) that moves it `displacement_px` pixels while the shutter is open."""
    return displacement_px * FPS * DEPTH / (CAM.fx * shutter)


class TestMotionBlurFactor:
    def test_sample_count_rule(self):
        blur = MotionBlur(shutter=0.5, max_step_px=0.5, max_samples=10)
        assert blur.sample_count(0.0) == 1
        assert blur.sample_count(0.4) == 1
        assert blur.sample_count(1.2) == 3  # ceil(1.2 / 0.5)
        assert blur.sample_count(4.9) == 10
        assert blur.sample_count(400.0) == 10  # capped
        assert blur.sample_count(math.inf) == 10
        assert MotionBlur().sample_count(50.0) == 1  # off

    def test_sample_offsets_are_midpoints_centred_on_the_instant(self):
        blur = MotionBlur(shutter=0.5)
        assert blur.sample_offsets(1) == (0.0,)
        offsets = blur.sample_offsets(5)
        assert offsets[2] == 0.0  # the middle sample of an odd count is the instant itself
        assert offsets == pytest.approx((-0.2, -0.1, 0.0, 0.1, 0.2))
        four = blur.sample_offsets(4)
        assert four == pytest.approx((-0.1875, -0.0625, 0.0625, 0.1875))
        assert sum(four) == pytest.approx(0.0, abs=1e-15)

    @pytest.mark.parametrize("bad", [-1.0, math.nan, "3", True])
    def test_sample_count_exceptions(self, bad):
        with pytest.raises(UserError, match="displacement_px"):
            MotionBlur(shutter=0.5).sample_count(bad)

    @pytest.mark.parametrize("bad", [0, -2, 1.5, True])
    def test_sample_offsets_exceptions(self, bad):
        with pytest.raises(UserError, match="count"):
            MotionBlur(shutter=0.5).sample_offsets(bad)

    def test_negative_shutter_is_refused(self):
        with pytest.raises(UserError, match="MotionBlur.shutter"):
            MotionBlur(shutter=-0.1)


class TestShutterDisplacement:
    def test_translating_plane_is_the_closed_form(self):
        shutter = 0.5
        scene = sinusoid_plane_scene(speed_for(12.5, shutter), shutter)
        view = FrameView.of(scene, 0)
        # fx · v · (shutter / fps) / Z, the same for every point of a fronto-parallel plane
        assert shutter_displacement(view, shutter) == pytest.approx(12.5, rel=1e-5)
        assert shutter_displacement(view, 1.0) == pytest.approx(25.0, rel=1e-5)
        assert blur_samples(view) == 13

    def test_a_still_scene_has_no_displacement(self):
        scene = sinusoid_plane_scene(0.0, 0.5)
        view = FrameView.of(scene, 0)
        assert shutter_displacement(view, 0.5) == 0.0
        assert blur_samples(view) == 1

    def test_camera_motion_counts(self):
        view = FrameView.of(paper_sequence("S4T1", size=(120, 160)), 1)
        full = shutter_displacement(view, 1.0)
        half = shutter_displacement(view, 0.5)
        assert 0 < half < full
        assert full / 2 == pytest.approx(half, rel=0.05)  # nearly constant speed over a frame
        assert shutter_displacement(view, 0.0) == 0.0

    def test_reaching_the_near_plane_takes_the_most_samples(self):
        scene = sinusoid_plane_scene(0.0, 0.5, depth=0.3)
        fast = ConstantVelocity((0.0, 0.0, 0.0), (-20.0, 0.0, 0.0))  # 0.5 m towards the camera a shutter
        objects = (SceneObject("plane", scene.objects[0].mesh, 0, fast),)
        blur = Factors(motion_blur=MotionBlur(0.5))
        scene = Scene(objects, scene.camera, num_frames=2, fps=FPS, textures=scene.textures, factors=blur)
        view = FrameView.of(scene, 0)
        assert shutter_displacement(view, 0.5) == math.inf
        assert blur_samples(view) == 32

    @pytest.mark.parametrize("bad", [-0.5, 1.5, math.nan, "0.5"])
    def test_exceptions(self, bad):
        with pytest.raises(UserError, match="shutter"):
            shutter_displacement(FrameView.of(sinusoid_plane_scene(1.0, 0.5), 0), bad)


class TestMotionBlurredImage:
    def test_exposure_zero_is_exactly_the_sharp_image(self):
        scene = paper_sequence("complex-S4T4", size=(48, 64))
        closed = scene.with_factors(motion_blur=MotionBlur(shutter=0.0))
        view = FrameView.of(closed, 2)
        assert torch.equal(motion_blurred_image(view), render_image(view))
        outputs = ("image1", "image2")
        sharp, zero = render_pair(scene, 2, outputs=outputs), render_pair(closed, 2, outputs=outputs)
        assert all(torch.equal(sharp[key], zero[key]) for key in outputs)

    def test_a_still_scene_is_exactly_the_sharp_image(self):
        scene = sinusoid_plane_scene(0.0, 0.8)
        view = FrameView.of(scene, 0)
        assert torch.equal(motion_blurred_image(view), render_image(view))

    @pytest.mark.parametrize(
        ("options", "tolerance"), [(dict(supersample=1, filter_sigma=0.0), 1e-3), ({}, 1e-3)]
    )
    def test_translating_plane_is_the_box_filtered_shift(self, options, tolerance):
        shutter, displacement = 0.5, 19.5
        scene = sinusoid_plane_scene(speed_for(displacement, shutter), shutter)
        view = FrameView.of(scene, 0)
        assert blur_samples(view) == 20
        sharp = render_image(view, **options)
        blurred = motion_blurred_image(view, **options)
        # A box filter of width D over a sinusoid of wavelength λ scales it by sinc(D / λ) around its mean,
        # without a shift, the shutter being centred on the instant.
        wavelength = CAM.fx * PERIOD / DEPTH
        x = math.pi * displacement / wavelength
        mean = sharp.mean(-1, keepdim=True)  # four whole periods a row
        expected = mean + math.sin(x) / x * (sharp - mean)
        error = (blurred - expected)[:, 2:-2, 2:-2].abs().max()
        assert float(error) < tolerance
        assert float((blurred - sharp).abs().max()) > 0.05  # the blur does something

    @pytest.mark.parametrize("camera", ["left", "right"])
    def test_mean_of_the_sub_frame_renders(self, camera):
        scene = paper_sequence("complex-S4T4", size=(48, 64), baseline=0.54)
        path = shutter_displacement(FrameView.of(scene, 3, camera=camera), 0.5)
        scene = scene.with_factors(motion_blur=MotionBlur(shutter=0.5, max_step_px=path / 4.5))
        view = FrameView.of(scene, 3, camera=camera)
        count = blur_samples(view)
        assert count == 5
        calls = []

        def render(sub, textures=None, **options):
            calls.append(sub)
            return render_image(sub, textures, **options)

        blurred = motion_blurred_image(view, render=render, supersample=1)
        offsets = scene.factors.motion_blur.sample_offsets(count)
        assert len(calls) == count and calls[count // 2] is view  # the instant reuses the view
        assert [sub.frame for sub in calls] == pytest.approx([3 + o for o in offsets])
        expected = sum(
            render_image(FrameView.of(scene, 3 + o, camera=camera), supersample=1) for o in offsets
        )
        torch.testing.assert_close(blurred, expected / count, atol=1e-6, rtol=0)

    def test_render_pair_blurs_its_images(self):
        scene = paper_sequence("S4T1", size=(48, 64)).with_factors(motion_blur=MotionBlur(shutter=0.5))
        pair = render_pair(scene, 1, outputs=("image1", "image2"), supersample=1)
        for key, frame in (("image1", 1), ("image2", 2)):
            expected = motion_blurred_image(FrameView.of(scene, frame), supersample=1)
            assert torch.equal(pair[key], expected)
            assert not torch.equal(pair[key], render_image(FrameView.of(scene, frame), supersample=1))
        assert pair["image1"].dtype == torch.float32

    def test_a_camera_pose_of_its_own_is_blurred_and_differentiable(self):
        scene = paper_sequence("S4T1", size=(36, 48)).with_factors(motion_blur=MotionBlur(shutter=0.5))
        plain = motion_blurred_image(FrameView.of(scene, 1), supersample=1)
        pose = scene.camera_pose(1).clone().requires_grad_(True)
        image = motion_blurred_image(FrameView.of(scene, 1, camera_pose=pose), supersample=1)
        torch.testing.assert_close(image.detach(), plain, atol=1e-5, rtol=0)
        image.mean().backward()
        assert pose.grad is not None and bool(torch.isfinite(pose.grad).all()) and bool(pose.grad.any())

    def test_exceptions(self):
        view = FrameView.of(sinusoid_plane_scene(1.0, 0.5), 0)
        with pytest.raises(UserError, match="blur must be"):
            motion_blurred_image(view, blur=0.5)

    def test_default_shutter(self):
        assert MotionBlur(shutter=DEFAULT_SHUTTER).on and DEFAULT_SHUTTER == 0.5


class TestBenchFactors:
    def test_rows(self, capsys):
        from torchflow.tools.bench_factors import bench_factors

        rows = bench_factors(["S4T1"], ["blur"], 1, "cpu", size=(24, 32), supersample=1)
        assert len(rows) == 1 and rows[0]["factor"] == "blur" and rows[0]["plain_ms"] > 0
        assert len(rows[0]["samples"]) == 2 and all(n >= 1 for n in rows[0]["samples"])
        assert "samples" in capsys.readouterr().out
