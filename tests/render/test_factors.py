"""Fog, light and sensor factors: their laws per pixel, their statistics, and unchanged ground truth."""

from __future__ import annotations

import math

import pytest
import torch

from torchflow.render.atmosphere import fog_image, optical_depth, ray_distance
from torchflow.render.formation import factor_images
from torchflow.render.sensor import noise_seed, sensor_linear, tone_curve, vignetting_map
from torchflow.scene import Fog, LightChange, Sensor
from torchflow.scene.lighting import Lighting
from torchflow.scene.presets import paper_sequence
from torchflow.truth import OUTPUTS, STEREO_OUTPUTS, render_pair
from torchflow.view import FrameView

SIZE = dict(size=(48, 64))
IMAGES = ("image1", "image2")
SHARP = dict(supersample=1, filter_sigma=0.0)
TRUTH = tuple(sorted(n for n in OUTPUTS.keys() - STEREO_OUTPUTS if not n.startswith("image")))


@pytest.fixture(scope="module")
def scene():
    return paper_sequence("S4T4", **SIZE)


@pytest.fixture(scope="module")
def plain(scene):
    return render_pair(scene, 0, outputs=(*IMAGES, "depth"), dtype=torch.float64, **SHARP)


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, torch.Tensor):
        return a.dtype == b.dtype and a.shape == b.shape and torch.equal(a.nan_to_num(7.0), b.nan_to_num(7.0))
    return a == b


FACTORS = {
    "fog": dict(fog=Fog(density=0.02)),
    "fog_height": dict(fog=Fog(density=0.05, height_falloff=3.0)),
    "light": dict(light_change=LightChange(exposure_per_frame=0.5)),
    "sensor": dict(sensor=Sensor(shot=0.01, read=0.01, gain=1.5, vignetting=0.5, gamma=2.2, seed=3)),
}


class TestGroundTruth:
    @pytest.mark.parametrize("name", sorted(FACTORS))
    def test_bit_identical_with_factor(self, scene, name):
        on = scene.with_factors(**FACTORS[name])
        truth = render_pair(scene, 1, outputs=TRUTH)
        assert _same(render_pair(on, 1, outputs=TRUTH), truth)
        with_images = render_pair(on, 1, outputs=(*TRUTH, *IMAGES))
        assert _same({k: with_images[k] for k in truth}, truth)
        assert not torch.equal(with_images["image1"], render_pair(scene, 1, outputs=IMAGES)["image1"])

    def test_off_is_the_plain_image(self, scene):
        off = scene.with_factors(fog=Fog(density=0.0), sensor=Sensor(seed=5))
        a = render_pair(off, 0, outputs=(*IMAGES, "image1_linear"))
        b = render_pair(scene, 0, outputs=IMAGES)
        assert torch.equal(a["image1"], b["image1"]) and torch.equal(a["image1_linear"], b["image1"])


class TestFog:
    def test_koschmieder_per_pixel(self, scene, plain):
        fog = Fog(density=0.03, airlight=(0.7, 0.75, 0.9))
        foggy = render_pair(scene.with_factors(fog=fog), 0, outputs=IMAGES, **SHARP)
        depth = plain["depth"]
        cam = scene.intrinsics
        rx, ry = cam.pixel_rays(torch.float64)
        d = depth * torch.sqrt(rx[None, :] ** 2 + ry[:, None] ** 2 + 1)
        t = torch.exp(-fog.density * d)  # 0 on sky (d = inf)
        airlight = torch.tensor(fog.airlight, dtype=torch.float64)[:, None, None]
        expected = plain["image1"].double() * t + airlight * (1 - t)
        torch.testing.assert_close(foggy["image1"].double(), expected, atol=2e-6, rtol=0)
        sky = torch.isinf(depth)
        assert sky.any() and torch.allclose(foggy["image1"][:, sky].double(), airlight[:, :, 0], atol=1e-6)
        assert (foggy["image1"] - plain["image1"]).abs().max() > 0.05

    def test_distance_is_along_the_ray(self, scene):
        view = FrameView.of(scene, 0)
        d = ray_distance(view)
        z = view.fragments().depth[0]
        surface = torch.isfinite(z)
        assert torch.all(d[surface] >= z[surface]) and torch.isinf(d[~surface]).all()
        rx, ry = scene.intrinsics.pixel_rays()
        torch.testing.assert_close(
            d[surface], (z * torch.sqrt(rx[None] ** 2 + ry[:, None] ** 2 + 1))[surface]
        )

    def test_height_falloff_closed_form(self, scene):
        fog = Fog(density=0.05, height_falloff=2.0)
        view = FrameView.of(scene, 0, dtype=torch.float64)
        tau = optical_depth(view, fog)
        d = ray_distance(view)
        pose = view.world_T_camera
        zc = float(pose[2, 3])
        rx, ry = scene.intrinsics.pixel_rays(torch.float64)
        for j, i in ((40, 10), (30, 50), (5, 32)):
            w = pose[:3, :3] @ torch.stack((rx[i], ry[j], torch.tensor(1.0, dtype=torch.float64)))
            w = w / w.norm()
            if math.isinf(float(d[j, i])):
                expected = fog.density * math.exp(-zc / 2.0) * 2.0 / float(w[2]) if w[2] > 0 else math.inf
            else:  # midpoint rule along the ray
                s = (torch.arange(20000, dtype=torch.float64) + 0.5) / 20000 * d[j, i]
                expected = float((fog.density * torch.exp(-(zc + s * w[2]) / 2.0)).mean() * d[j, i])
            assert math.isclose(float(tau[j, i]), expected, rel_tol=1e-6), (j, i)

    def test_off_returns_input(self, scene):
        view = FrameView.of(scene, 0)
        image = torch.rand(3, 48, 64)
        assert fog_image(image, view, Fog()) is image


class TestSensor:
    @pytest.mark.parametrize("level", [0.05, 0.3, 0.8])
    def test_noise_mean_and_variance_per_level(self, scene, level):
        sensor = Sensor(shot=0.004, read=0.02, gain=2.0, seed=11)
        image = torch.full((3, 200, 300), level, dtype=torch.float64)
        y = sensor_linear(image, scene.intrinsics, sensor, 0)  # no vignetting: the camera is not read
        mean, var = sensor.gain * level, sensor.gain**2 * (sensor.shot * level + sensor.read**2)
        n = y.numel()
        assert abs(float(y.mean()) - mean) < 4 * math.sqrt(var / n)
        assert abs(float(y.var()) / var - 1) < 4 * math.sqrt(2 / n)

    def test_deterministic_per_seed_frame_camera(self, scene):
        sensor = Sensor(read=0.05, seed=1)
        image = torch.full((3, 48, 64), 0.5)
        cam = scene.intrinsics
        a = sensor_linear(image, cam, sensor, 2)
        assert torch.equal(a, sensor_linear(image, cam, sensor, 2))
        for other in (sensor_linear(image, cam, sensor, 3), sensor_linear(image, cam, sensor, 2, "right"),
                      sensor_linear(image, cam, Sensor(read=0.05, seed=2), 2)):  # fmt: skip
            assert not torch.equal(a, other)
        assert noise_seed(1, 2, "left") == noise_seed(1, 2.0, "left")

    def test_pair_reproducible(self, scene):
        noisy = scene.with_factors(sensor=Sensor(shot=0.01, read=0.01, seed=4))
        a = render_pair(noisy, 0, outputs=IMAGES, **SHARP)
        b = render_pair(noisy, 0, outputs=IMAGES, **SHARP)
        assert torch.equal(a["image1"], b["image1"]) and not torch.equal(a["image1"], a["image2"])

    def test_vignetting_is_cos4(self, scene):
        cam = scene.intrinsics
        v = vignetting_map(cam, 1.0, torch.float64)
        rx, ry = cam.pixel_rays(torch.float64)
        cos = 1 / torch.sqrt(rx[0] ** 2 + ry[0] ** 2 + 1)
        assert math.isclose(float(v[0, 0]), float(cos**4), rel_tol=1e-12)
        assert torch.allclose(vignetting_map(cam, 0.4, torch.float64), 1 - 0.4 * (1 - v))

    def test_order_and_linear_output(self, scene, plain):
        sensor = Sensor(gain=3.0, vignetting=0.5, gamma=2.2)
        out = render_pair(scene.with_factors(sensor=sensor), 0, outputs=("image1", "image1_linear"), **SHARP)
        v = vignetting_map(scene.intrinsics, 0.5)
        linear = plain["image1"] * v * 3.0
        torch.testing.assert_close(out["image1_linear"], linear)
        assert out["image1_linear"].max() > 1
        torch.testing.assert_close(out["image1"], linear.clamp(0, 1) ** (1 / 2.2))

    def test_linear_image_round_trips_through_exr(self, scene, tmp_path):
        from torchflow.io.exr import read_exr, write_exr

        bright = scene.with_factors(sensor=Sensor(gain=4.0, read=0.01))
        linear = render_pair(bright, 0, outputs=("image1_linear",), **SHARP)["image1_linear"]
        write_exr(tmp_path / "linear.exr", dict(zip("RGB", linear, strict=True)))
        back = read_exr(tmp_path / "linear.exr")
        assert linear.max() > 1 and torch.equal(torch.stack([back[c] for c in "RGB"]), linear)

    def test_tone_curve(self):
        x = torch.tensor([-0.2, 0.0, 0.25, 1.0, 1.7])
        assert torch.equal(tone_curve(x, 1.0), x.clamp(0, 1))
        torch.testing.assert_close(tone_curve(x, 2.0), torch.tensor([0.0, 0.0, 0.5, 1.0, 1.0]))


class TestLight:
    def test_exposure_between_frames(self, scene, plain):
        change = LightChange(exposure_per_frame=-0.5)
        out = render_pair(scene.with_factors(light_change=change), 0, outputs=IMAGES, **SHARP)
        assert torch.equal(out["image1"], plain["image1"])  # frame 0: 2^0
        torch.testing.assert_close(out["image2"], plain["image2"] * 2**-0.5)

    def test_formation_order(self, scene):
        view = FrameView.of(scene, 2)
        image = torch.rand(3, 48, 64)
        factors = scene.factors.replaced(
            fog=Fog(density=0.02), light_change=LightChange(exposure_per_frame=1.0), sensor=Sensor(gain=0.5)
        )
        shown, linear = factor_images(image, view, factors)
        expected = fog_image(image, view, factors.fog) * 4.0 * 0.5
        torch.testing.assert_close(linear, expected)
        torch.testing.assert_close(shown, expected.clamp(0, 1))

    def test_light_colour_tints_the_image(self, scene, plain):
        lighting = Lighting(colour=(1.0, 0.8, 0.5))
        out = render_pair(scene, 0, outputs=IMAGES, lighting=lighting, **SHARP)
        expected = plain["image1"] * torch.tensor(lighting.colour)[:, None, None]
        torch.testing.assert_close(out["image1"], expected.float())

    def test_time_of_day_changes_images_not_truth(self, scene):
        dusk = Lighting.at(20.0, latitude_deg=50.0)
        truth = render_pair(scene, 0, outputs=TRUTH)
        lit = render_pair(scene, 0, outputs=(*TRUTH, "image1"), lighting=dusk)
        assert _same({k: lit[k] for k in truth}, truth)
        noon = render_pair(scene, 0, outputs=("image1",), lighting=Lighting.at(12.0, latitude_deg=50.0))
        assert lit["image1"].mean() < 0.6 * noon["image1"].mean()
        assert lit["image1"][0].mean() > lit["image1"][2].mean()  # orange


class TestTimeOfDay:
    def test_from_sun_direction_and_colour(self):
        high, low = Lighting.from_sun(90.0, 0.0), Lighting.from_sun(5.0, 90.0)
        assert high.colour == (1.0, 1.0, 1.0) and math.isclose(high.sun, 0.65)
        assert all(
            math.isclose(a, b, abs_tol=1e-12) for a, b in zip(high.sun_direction, (0, 0, 1), strict=True)
        )
        el = math.radians(5.0)
        assert all(
            math.isclose(a, b, abs_tol=1e-12)
            for a, b in zip(low.sun_direction, (0, math.cos(el), math.sin(el)), strict=True)
        )
        assert low.sun < 0.5 * high.sun and low.colour[0] == 1.0 and low.colour[2] < 0.5
        assert Lighting.from_sun(-5.0, 0.0).sun == 0.0

    def test_at_known_positions(self):
        noon = Lighting.at(12.0, latitude_deg=40.0, day_of_year=81)  # equinox: declination ~0
        elevation = math.degrees(math.asin(noon.sun_direction[2]))
        assert abs(elevation - 50.0) < 0.5 and noon.sun_direction[0] < 0  # due south of a road heading north
        rise = Lighting.at(6.0, latitude_deg=40.0, day_of_year=81)
        assert abs(rise.sun_direction[2]) < 0.01 and rise.sun_direction[1] < -0.99  # due east: -y
        east_road = Lighting.at(6.0, latitude_deg=40.0, day_of_year=81, road_heading_deg=90.0)
        assert east_road.sun_direction[0] > 0.99

    @pytest.mark.parametrize(
        ("call", "name"),
        [
            (lambda: Lighting.at(25.0), "hour"),
            (lambda: Lighting.at(12.0, latitude_deg=91.0), "latitude_deg"),
            (lambda: Lighting.at(12.0, day_of_year=0), "day_of_year"),
            (lambda: Lighting.from_sun(95.0, 0.0), "elevation_deg"),
            (lambda: Lighting.from_sun(10.0, math.nan), "azimuth_deg"),
            (lambda: Lighting.from_sun(10.0, 0.0, sun=-1.0), "sun"),
            (lambda: Lighting(colour=(1.0, -0.1, 1.0)), "colour"),
        ],
    )
    def test_bad_input_names_the_argument(self, call, name):
        with pytest.raises(ValueError, match=name):
            call()
