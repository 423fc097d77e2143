"""`torchflow.scene.random_content`: "classic" is RandomRanges with every street-content draw off,
"full" with every one on (the default), and every RandomRanges field is either today's draw or a row of
CONTENT_RANGES."""

import dataclasses
from dataclasses import fields

import pytest

from torchflow.errors import UserError
from torchflow.scene.random_content import CONTENT_RANGES, RANGES, classic_ranges, full_ranges, named_ranges
from torchflow.scene.random_ranges import CLASSIC_CONTENT
from torchflow.scene.random_scenes import RANDOM_FACTORS, RandomRanges, random_pair

# The draws of the random preset before the street content (and its factors, RANDOM_FACTORS).
CLASSIC_FIELDS = {
    "speed_mps", "texture", "vehicles", "yaw_amplitude_deg", "pitch_amplitude_deg", "building_seed",
    "start_x", "baseline", "camera_height", "fov_deg", "sun_elevation_deg", "sun_azimuth_deg",
    "vehicle_scale", "vehicle_colours",
}  # fmt: skip


def test_every_field_is_classic_or_content():
    new = {f.name for f in fields(RandomRanges)} - CLASSIC_FIELDS - set(RANDOM_FACTORS) - set(CONTENT_RANGES)
    assert not new, (
        f"RandomRanges fields {sorted(new)} are new: add each to CLASSIC_CONTENT in "
        "torchflow/scene/random_ranges.py (its off value; its default is its range when on), or to "
        "CLASSIC_FIELDS here if it is not street content"
    )


def test_classic_and_full():
    classic, full, default = classic_ranges(), full_ranges(), RandomRanges()
    for f in fields(RandomRanges):
        if f.name in CONTENT_RANGES:
            off, on = CONTENT_RANGES[f.name]
            assert getattr(classic, f.name) == off and getattr(full, f.name) == on and off != on
        else:
            assert getattr(classic, f.name) == getattr(full, f.name) == getattr(default, f.name)
    assert named_ranges("classic") == classic and named_ranges("full") == full
    assert named_ranges("default") == default and RANGES == ("default", "classic", "full")


def test_full_is_the_default_and_classic_is_the_content_off():
    assert full_ranges() == RandomRanges() and classic_ranges() == RandomRanges.classic()
    assert {name: getattr(classic_ranges(), name) for name in CONTENT_RANGES} == CLASSIC_CONTENT
    assert RandomRanges.classic(vehicles=(1, 1)) == dataclasses.replace(classic_ranges(), vehicles=(1, 1))


def test_full_adds_content_to_the_same_pair():
    classic, _, _ = random_pair(0, 4, classic_ranges(), (24, 32))
    # With the straight street and the box cars kept, the added content leaves every other draw as it was.
    added = dataclasses.replace(full_ranges(), roads=CLASSIC_CONTENT["roads"], vehicle_kinds=None)
    full, _, _ = random_pair(0, 4, added, (24, 32))
    assert full.objects[: len(classic.objects)] == classic.objects
    assert len(full.objects) >= len(classic.objects) + CONTENT_RANGES["furniture"][1][0]


def test_errors():
    with pytest.raises(UserError, match="ranges must be one of default, classic, full, got 'wide'"):
        named_ranges("wide")
    with pytest.raises(TypeError, match="unicorns"):
        RandomRanges.classic(unicorns=(1, 2))
