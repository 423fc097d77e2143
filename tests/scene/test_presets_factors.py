"""Factor sequences and keyword strengths of the paper's presets: each named sequence renders other
images than its base, keeps its ground truth bit for bit, and each keyword sets its record."""

from __future__ import annotations

import math

import pytest
import torch

from torchflow import render_pair
from torchflow.scene.lighting import Lighting
from torchflow.scene.presets import (
    DUSK,
    FACTOR_SEQUENCES,
    FACTOR_STRENGTHS,
    PAPER_SEQUENCES,
    paper_sequence,
)
from torchflow.truth import OUTPUTS

SIZE = dict(size=(30, 40))
TRUTH = sorted(o for o in OUTPUTS if "image" not in o and "disparity" not in o)
IMAGES = ("image1", "image2")


def _assert_bitwise_equal(a, b, key: str) -> None:
    if isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and torch.equal(a.nan_to_num(-7.0), b.nan_to_num(-7.0)), key
        assert torch.equal(a.isnan(), b.isnan()), key
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), key
        for name in a:
            _assert_bitwise_equal(a[name], b[name], f"{key}.{name}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), key
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_bitwise_equal(x, y, f"{key}[{i}]")
    else:
        assert a == b, key


class TestFactorSequences:
    def test_names_and_bases(self):
        for name, levels in FACTOR_SEQUENCES.items():
            base, _, _ = name.partition("+")
            assert base in PAPER_SEQUENCES and levels and set(levels) <= set(FACTOR_STRENGTHS)

    @pytest.mark.parametrize("name", sorted(FACTOR_SEQUENCES))
    def test_renders_other_images_than_its_base(self, name):
        scene = paper_sequence(name, **SIZE)
        base = paper_sequence(name.partition("+")[0], **SIZE)
        assert scene.meta["factors"] == FACTOR_SEQUENCES[name] and scene.name == name
        ours, plain = render_pair(scene, 0, outputs=IMAGES), render_pair(base, 0, outputs=IMAGES)
        assert any(not torch.equal(ours[k], plain[k]) for k in IMAGES)

    def test_fog_keeps_every_ground_truth_output_bit_for_bit(self):
        ours = render_pair(paper_sequence("S4T4+fog", **SIZE), 0, outputs=TRUTH + ["image1"])
        plain = render_pair(paper_sequence("S4T4", **SIZE), 0, outputs=TRUTH + ["image1"])
        for key in TRUTH:
            _assert_bitwise_equal(ours[key], plain[key], key)
        assert not torch.equal(ours["image1"], plain["image1"])

    def test_keywords_override_a_named_level(self):
        scene = paper_sequence("S4T4+fog", fog=0.05, **SIZE)
        assert scene.factors.fog.density == 0.05


class TestStrengths:
    def test_each_keyword_sets_its_record(self):
        scene = paper_sequence(
            "S1T1", fog=0.02, blur=0.5, noise=0.1, exposure=-0.5, specular=0.3, wet=0.7, shadows=0.8, **SIZE
        )
        f = scene.factors
        assert f.fog.density == 0.02 and f.motion_blur.shutter == 0.5
        assert f.sensor.read == 0.1 and math.isclose(f.sensor.shot, 0.02)
        assert f.light_change.exposure_per_frame == -0.5
        assert f.materials.specular == 0.3 and f.materials.wet_road == 0.7
        assert f.shadows.enabled and math.isclose(f.shadows.darkness, 0.2)
        assert set(f.on) == {"fog", "motion_blur", "sensor", "light_change", "materials", "shadows"}

    def test_zero_strengths_change_nothing(self):
        plain = paper_sequence("S1T1", **SIZE)
        zero = paper_sequence(
            "S1T1", fog=0, blur=0, noise=0, exposure=0, specular=0, wet=0, shadows=0, **SIZE
        )
        assert zero.factors == plain.factors and zero.factors.on == ()
        assert paper_sequence("S1T1", dusk=0, **SIZE).lighting == plain.lighting

    def test_dusk_and_hour_set_the_lighting(self):
        blended = paper_sequence("S1T1", dusk=1.0, **SIZE).lighting
        for name in ("sun_direction", "sun", "ambient", "sky_horizon", "sky_zenith", "colour"):
            assert getattr(blended, name) == pytest.approx(getattr(DUSK, name), abs=1e-12), name
        half = paper_sequence("S1T1", dusk=0.5, **SIZE).lighting
        assert half.sun == pytest.approx((Lighting().sun + DUSK.sun) / 2, abs=1e-15)
        noon = paper_sequence("S1T1", hour=12.0, **SIZE).lighting
        assert noon == Lighting.at(12.0) and paper_sequence("S1T1", hour=9.0, **SIZE).lighting == Lighting.at(
            9.0
        )
        assert DUSK.sun < noon.sun and DUSK.colour[2] < noon.colour[2] <= 1.0
        assert paper_sequence("S1T1", hour=0.0, **SIZE).lighting.sun == 0.0  # the sun below the horizon

    def test_dusk_is_the_light_it_has_rendered_with(self):
        """DUSK keeps the values S4T4+dusk has rendered with since the factor came: a sun 7.8° up to the
        left of the road, dim and orange, under a darkened, warmed sky."""
        assert DUSK.sun_direction == (0.11941147362065095, 0.9834419637346119, 0.13631875855345355)
        assert (DUSK.sun, DUSK.ambient) == (0.11566847570746336, 0.1772637517106907)
        assert DUSK.colour == (1.0, 0.8135136782933381, 0.5897300922453438)
        elevation = math.degrees(math.asin(DUSK.sun_direction[2] / math.hypot(*DUSK.sun_direction)))
        assert elevation == pytest.approx(7.83, abs=0.01)

    @pytest.mark.parametrize(
        ("kwargs", "match"),
        [
            ({"fgo": 0.1}, "fgo"),
            ({"fog": -0.1}, "fog"),
            ({"fog": math.nan}, "fog"),
            ({"blur": 1.5}, "blur"),
            ({"shadows": True}, "shadows"),
            ({"hour": 25.0}, "hour"),
            ({"hour": -1.0}, "hour"),
            ({"dusk": 0.5, "hour": 12.0}, "dusk"),
        ],
    )
    def test_bad_strengths_name_the_argument(self, kwargs, match):
        with pytest.raises(ValueError, match=match):
            paper_sequence("S4T4", **kwargs, **SIZE)

    def test_unknown_factor_sequence(self):
        with pytest.raises(ValueError, match="S4T4\\+rain"):
            paper_sequence("S4T4+rain")
        with pytest.raises(ValueError, match="hour"):
            paper_sequence("S4T4", hour=24.5)
