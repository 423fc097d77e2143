"""Shadows: the sun's shadow map against a hand-made occluder over a plane, the shadow in the image,
a moving occluder's shadow, one sun raster a frame, and unchanged ground truth."""

from __future__ import annotations

import pytest
import torch

from torchflow import Intrinsics
from torchflow.render import render_image
from torchflow.render import shadows as shadow_module
from torchflow.render.shadows import sun_shadow_map
from torchflow.scene import Shadows, primitives
from torchflow.scene.factors import Factors
from torchflow.scene.lighting import Lighting
from torchflow.scene.materials import Material
from torchflow.scene.presets import paper_sequence
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.textures import Texture
from torchflow.scene.trajectory import ConstantVelocity, OnboardCamera, Static
from torchflow.truth import OUTPUTS, STEREO_OUTPUTS, render_pair
from torchflow.truth import frames as frames_module
from torchflow.view import FrameView

CAM = Intrinsics(fx=100.0, fy=100.0, cx=80.0, cy=60.0, width=160, height=120)
HEIGHT = 4.0  # m, the occluder over the plane
SUN = (0.6, 0.0, 0.8)  # the shadow falls HEIGHT · 0.6 / 0.8 = 3 m towards -x
SPEED = 12.0  # m/s of the moving occluder along +y: 1 m a frame at 12 fps
FPS = 12.0
SHARP = dict(supersample=1, filter_sigma=0.0)
TRUTH = tuple(sorted(n for n in OUTPUTS.keys() - STEREO_OUTPUTS if not n.startswith("image")))


def occluder_scene(darkness: float = 0.0, speed: float = 0.0) -> Scene:
    """A 40 m plane at z = 0 under a 4 m square at z = HEIGHT, x and y in [-2, 2] at frame 0 (moving at
    `speed` m/s along y), lit by the sun along SUN."""
    plane = primitives.grid(
        (-20.0, -20.0, 0.0), (40.0, 0.0, 0.0), (0.0, 40.0, 0.0), 8, 8, int(Material.ROAD_PLAIN)
    )
    square = primitives.grid(
        (-2.0, -2.0, HEIGHT), (4.0, 0.0, 0.0), (0.0, 4.0, 0.0), 2, 2, int(Material.FACADE)
    )
    grey = Texture(torch.full((3, 4, 4), 0.5), (1.0, 1.0))
    moving = ConstantVelocity((0.0, 0.0, 0.0), (0.0, speed, 0.0)) if speed else Static()
    return Scene(
        (SceneObject("plane", plane, 0, Static()), SceneObject("square", square, 1, moving)),
        CameraRig(CAM, OnboardCamera(start=(0.0, 0.0, 30.0))),
        num_frames=2,
        fps=FPS,
        textures={int(Material.ROAD_PLAIN): grey, int(Material.FACADE): grey},
        lighting=Lighting(sun_direction=SUN),
        factors=Factors(shadows=Shadows(enabled=True, resolution=512, darkness=darkness)),
    )


def looking_down() -> torch.Tensor:
    """world_T_camera of a camera 30 m over the origin looking straight down (x right = world x)."""
    pose = torch.eye(4, dtype=torch.float64)
    pose[:3, :3] = torch.tensor([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]], dtype=torch.float64)
    pose[:3, 3] = torch.tensor([0.0, 0.0, 30.0], dtype=torch.float64)
    return pose


def ground_share(view, shadow_map, points_xy: torch.Tensor, z: float = 0.0) -> torch.Tensor:
    """The map's sun share at world points (x, y, z) of a horizontal surface."""
    world = torch.cat((points_xy, torch.full_like(points_xy[:, :1], z), torch.ones_like(points_xy[:, :1])), 1)
    camera = (view.camera_T_world @ world.T)[:3].to(view.dtype)
    up = view.camera_T_world[:3, :3] @ torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    sun = torch.tensor(SUN, dtype=torch.float64)
    sun_cam = view.camera_T_world[:3, :3] @ (sun / sun.norm())
    bias = shadow_map.face_bias(up[None], sun_cam).expand(points_xy.shape[0])
    return shadow_map.sun_share(tuple(camera), bias)


def rectangle_distance(xy: torch.Tensor, low, high) -> torch.Tensor:
    """Signed distance of points to an axis-aligned rectangle's boundary, < 0 inside."""
    low, high = torch.tensor(low, dtype=xy.dtype), torch.tensor(high, dtype=xy.dtype)
    outside = torch.maximum(low - xy, xy - high)
    return torch.where((outside <= 0).all(1), outside.max(1).values, outside.clamp(min=0).norm(dim=1))


GRID = torch.stack(
    torch.meshgrid(torch.linspace(-12, 12, 97), torch.linspace(-12, 12, 97), indexing="ij"), -1
)
GROUND = GRID.reshape(-1, 2).double()


class TestShadowMap:
    @pytest.mark.parametrize("frame", (0, 1))
    def test_hand_made_occluder(self, frame):
        """Ground points are shadowed exactly where the square, moved 3 m along -x by the sun, covers them
        (beyond a texel and a half of its edges); the square itself is lit."""
        scene = occluder_scene(speed=SPEED)
        view = FrameView.of(scene, frame, camera_pose=looking_down(), dtype=torch.float64)
        shadow_map = sun_shadow_map(view)
        assert shadow_map.texel <= 0.125
        shift = HEIGHT * SUN[0] / SUN[2]
        y0 = SPEED * frame / FPS
        distance = rectangle_distance(GROUND, (-2 - shift, -2 + y0), (2 - shift, 2 + y0))
        share = ground_share(view, shadow_map, GROUND)
        margin = 1.5 * shadow_map.texel
        inside, outside = distance < -margin, distance > margin
        assert int(inside.sum()) > 100 and int(outside.sum()) > 1000
        assert torch.equal(share[inside], torch.zeros_like(share[inside]))
        assert torch.equal(share[outside], torch.ones_like(share[outside]))
        top = GROUND[rectangle_distance(GROUND, (-2, -2 + y0), (2, 2 + y0)) < -margin]
        assert torch.equal(
            ground_share(view, shadow_map, top, HEIGHT), torch.ones(top.shape[0], dtype=view.dtype)
        )

    def test_out_of_the_map_is_lit(self):
        view = FrameView.of(occluder_scene(), 0, camera_pose=looking_down())
        shadow_map = sun_shadow_map(view)
        far = torch.tensor([[500.0, 0.0], [0.0, -700.0]], dtype=torch.float64)
        assert ground_share(view, shadow_map, far).tolist() == [1.0, 1.0]


class TestShadowImage:
    def test_shadowed_pixels_keep_ambient_and_darkness(self):
        """In the shadow a pixel is texture · (ambient + darkness · sun · n · l), outside it unchanged."""
        darkness = 0.3
        scene = occluder_scene(darkness)
        plain_scene = Scene(
            scene.objects, scene.camera, 2, FPS, textures=scene.textures, lighting=scene.lighting
        )
        view = FrameView.of(scene, 0, camera_pose=looking_down(), dtype=torch.float64)
        on = render_image(view, **SHARP)
        off = render_image(
            FrameView.of(plain_scene, 0, camera_pose=looking_down(), dtype=torch.float64), **SHARP
        )
        fragments = view.fragments()
        ground = fragments.object_id[0] == 0
        rx, ry = CAM.pixel_rays(torch.float64)
        # the ground point of each pixel: the camera looks down from 30 m, x = 30 rx, y = -30 ry
        xy = torch.stack((30 * rx.expand(CAM.height, -1), -30 * ry[:, None].expand(-1, CAM.width)), -1)
        distance = rectangle_distance(xy.reshape(-1, 2), (-5.0, -2.0), (-1.0, 2.0)).view(
            CAM.height, CAM.width
        )
        texel = sun_shadow_map(view).texel
        lighting = scene.lighting
        n_l = SUN[2] / torch.tensor(SUN).norm().item()
        ratio = (lighting.ambient + darkness * lighting.sun * n_l) / (lighting.ambient + lighting.sun * n_l)
        shadowed = ground & (distance < -1.5 * texel)
        lit = ground & (distance > 1.5 * texel)
        assert int(shadowed.sum()) > 50
        torch.testing.assert_close(on[:, shadowed], off[:, shadowed] * ratio, rtol=0, atol=1e-9)
        torch.testing.assert_close(on[:, lit], off[:, lit], rtol=0, atol=1e-9)

    @pytest.mark.parametrize("supersample", (2,))
    def test_every_supersampling_path(self, supersample):
        scene = paper_sequence("complex-S4T4", size=(72, 96))
        on = scene.with_factors(shadows=Shadows(enabled=True))
        change = {}
        for mode in ("adaptive", "full"):
            images = [render_image(FrameView.of(s, 2), supersample=supersample, supersample_mode=mode)
                      for s in (scene, on)]  # fmt: skip
            change[mode] = images[1] - images[0]
        assert float(change["full"].abs().max()) > 0.1
        assert float((change["adaptive"] - change["full"]).abs().mean()) < 3e-3


class TestPair:
    @pytest.fixture(scope="class")
    @classmethod
    def scene(cls):
        return paper_sequence("complex-S4T4", size=(72, 96))

    def test_ground_truth_bit_identical(self, scene):
        on = scene.with_factors(shadows=Shadows(enabled=True))
        truth = render_pair(scene, 1, outputs=TRUTH)
        with_images = render_pair(on, 1, outputs=(*TRUTH, "image1", "image2"))
        for key, value in truth.items():
            if isinstance(value, torch.Tensor):
                assert torch.equal(value.nan_to_num(7.0), with_images[key].nan_to_num(7.0)), key
        plain = render_pair(scene, 1, outputs=("image1",))["image1"]
        assert float((with_images["image1"] - plain).abs().max()) > 0.1

    def test_one_sun_raster_a_frame(self, scene, monkeypatch):
        """A stereo pair's four images read two shadow maps, one a frame."""
        calls = []
        real = shadow_module.sun_shadow_map

        def counted(view, *args, **kwargs):
            calls.append(view.frame)
            return real(view, *args, **kwargs)

        monkeypatch.setattr(frames_module, "sun_shadow_map", counted)
        stereo = paper_sequence("complex-S4T4", size=(72, 96), baseline=0.5)
        on = stereo.with_factors(shadows=Shadows(enabled=True))
        render_pair(on, 0, outputs=("image1", "image2", "image_right1", "image_right2"))
        assert sorted(calls) == [0, 1]
