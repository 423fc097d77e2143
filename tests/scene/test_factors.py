"""The factors container: off by default, validated, replaced by name, carried by the scene."""

from __future__ import annotations

import math

import pytest

from torchflow.scene import Factors, Fog, LightChange, Materials, MotionBlur, Sensor, Shadows
from torchflow.scene.presets import paper_sequence


def test_default_is_off():
    assert Factors().on == () and paper_sequence("S1T1", size=(24, 32)).factors == Factors()


@pytest.mark.parametrize(
    ("build", "name"),
    [
        (lambda: MotionBlur(shutter=1.5), "shutter"),
        (lambda: MotionBlur(max_samples=0), "max_samples"),
        (lambda: Fog(density=-0.1), "density"),
        (lambda: Fog(density=math.nan), "density"),
        (lambda: Fog(airlight=(2.0, 0.0, 0.0)), "airlight"),
        (lambda: Materials(wet_road=2.0), "wet_road"),
        (lambda: Shadows(resolution=4), "resolution"),
        (lambda: LightChange(exposure_per_frame=math.inf), "exposure_per_frame"),
        (lambda: Sensor(gamma=0.0), "gamma"),
        (lambda: Sensor(seed=-1), "seed"),
        (lambda: Factors(fog=0.02), "fog"),
    ],
)
def test_bad_values_name_the_field(build, name):
    with pytest.raises(ValueError, match=name):
        build()


def test_with_factors_replaces_by_name():
    scene = paper_sequence("S1T1", size=(24, 32))
    fogged = scene.with_factors(fog=Fog(density=0.02), sensor=Sensor(read=0.01))
    assert fogged.factors.on == ("fog", "sensor") and scene.factors.on == ()
    assert fogged.objects is scene.objects
    with pytest.raises(ValueError, match="unknown factors"):
        scene.with_factors(haze=Fog(0.1))
