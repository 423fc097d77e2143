"""`torchflow.scene.random_content`: "classic" is RandomRanges with every street-content draw off,
"full" with every one on, and every RandomRanges field is either today's draw or a row of
CONTENT_RANGES."""

from dataclasses import fields

import pytest

from torchflow.errors import UserError
from torchflow.scene import random_content
from torchflow.scene.random_content import CONTENT_RANGES, RANGES, classic_ranges, full_ranges, named_ranges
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
        f"RandomRanges fields {sorted(new)} are new: add each to CONTENT_RANGES in "
        "torchflow/scene/random_content.py (its off value, its range when on), or to CLASSIC_FIELDS here "
        "if it is not street content"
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


def test_full_adds_content_to_the_same_pair():
    classic, _, _ = random_pair(0, 4, classic_ranges(), (24, 32))
    full, _, _ = random_pair(0, 4, full_ranges(), (24, 32))
    assert full.objects[: len(classic.objects)] == classic.objects  # the other draws are as they were
    assert len(full.objects) >= len(classic.objects) + CONTENT_RANGES["furniture"][1][0]


def test_errors(monkeypatch):
    with pytest.raises(UserError, match="ranges must be one of default, classic, full, got 'wide'"):
        named_ranges("wide")
    monkeypatch.setitem(random_content.CONTENT_RANGES, "unicorns", ((0, 0), (1, 2)))
    with pytest.raises(UserError, match="CONTENT_RANGES names unicorns, which are not RandomRanges fields"):
        full_ranges()
