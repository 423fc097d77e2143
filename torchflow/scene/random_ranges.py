"""`RandomRanges`: the ranges from which the random preset (`torchflow.scene.random_scenes.random_pair`)
draws each pair's scene, checked where they are made."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from torchflow.arguments import SEED_LIMIT
from torchflow.errors import UserError
from torchflow.scene import presets
from torchflow.scene.builders.roads import LAYOUTS
from torchflow.scene.random_furniture import MAX_FURNITURE
from torchflow.scene.random_people import PEOPLE_LIMITS
from torchflow.scene.random_roads import RoadRanges
from torchflow.scene.random_vehicles import VEHICLE_FIELDS, check_vehicle_field

__all__ = ["CLASSIC_CONTENT", "MAX_VEHICLES", "RANDOM_FACTORS", "RandomRanges"]

MAX_VEHICLES = 6
RANDOM_FACTORS = ("fog", "blur", "noise", "exposure", "specular", "wet", "shadows", "dusk")
"""The factor strengths (`presets.FACTOR_STRENGTHS`) the random preset draws, each from the RandomRanges
field of its name, in the order of their uniforms (a new factor is appended, after a field of its name)."""
CLASSIC_CONTENT = {
    "furniture": (0, 0),
    "vehicle_kinds": None,
    "parked": (0, 0),
    "pedestrians": (0, 0),
    "cyclists": (0, 0),
    "roads": RoadRanges(),
}
"""The street-content fields of `RandomRanges` and their values with the content off: the preset as it was
before the content (`RandomRanges.classic()`). Each content draw has a generator of its own, so with these
values every other draw of a pair is what it is with the content on."""


@dataclass(frozen=True)
class RandomRanges:
    """Inclusive (min, max) ranges from which preset="random" draws each pair's scene, uniformly.

    Attributes:
        speed_mps: camera speed in m/s (the paper's S1-S4 are 1.8-7.2).
        texture: road texture level T1-T4, an int.
        vehicles: number of moving vehicles, an int in 0-2 (the oncoming car, then the crossing car).
        yaw_amplitude_deg, pitch_amplitude_deg: camera perturbation amplitudes (the paper's is 0.25).
        building_seed: seed of the buildings along the street, an int >= 0.
        start_x: camera start along the road, metres.
        baseline: None (a mono camera), or the range of the stereo baseline in metres (0 < min).
        camera_height: camera height above the road, metres, in [0.3, 10] (the paper's 1.5).
        fov_deg: None (the paper's 35 mm lens on a 36 mm film back, 54.4°), or the range of the
            horizontal field of view in degrees, in [10, 150].
        sun_elevation_deg, sun_azimuth_deg: None (the default `Lighting`'s sun, 52.7° up at azimuth
            145°), or ranges of the sun's elevation ([1, 90]) and azimuth (degrees from +x, down the road,
            towards +y, the left). With one given, the other is the default's.
        vehicle_scale: size of each vehicle relative to the default car (4.2 × 1.8 × 1.5 m), in [0.5, 2].
        vehicle_colours: False: the first car PAINT, the second PAINT_2, the rest alternating; True: each
            car's paint drawn from `PAINTS`.
        furniture: number of street-furniture items (`torchflow.scene.random_furniture.street_furniture`:
            trees, poles, signs, ... on the sidewalks ahead), an int in 0-24 (default 6-16); drawn from a
            generator of its own, so the other draws stay as they are.
        pedestrians, cyclists: people likewise (`torchflow.scene.random_people.street_people`; 0-12 each,
            default 0-2 pedestrians and 0-1 cyclists).
        vehicle_kinds, parked: built vehicles with turning wheels (the moving vehicles rebuilt as kinds
            drawn from `vehicle_kinds`, default all four of "car", "van", "bus", "truck"; None: the box
            cars) and parked ones along the kerbs (default 0-3),
            `torchflow.scene.random_vehicles.street_vehicles`.
        roads: the street layout and the camera's route through it (`random_roads.RoadRanges`), from a
            generator of its own; the default draws each of `roads.LAYOUTS` (straight, curve, T and X
            junction) equally often, with crosswalks.
        fog, blur, noise, exposure, specular, wet, shadows, dusk: ranges of the factor strengths
            (`torchflow.scene.presets.FACTOR_STRENGTHS`: fog -> Fog.density, blur -> MotionBlur.shutter,
            ...); (0, 0): off. Each is drawn for every pair.

    Vehicles beyond the first two (`vehicles` up to MAX_VEHICLES = 6) alternate between more oncoming
    cars further down the far lane and cars ahead in the camera's lane, driving the same way.

    The street content (`CLASSIC_CONTENT`'s fields) is on by default; `RandomRanges.classic()` is the
    preset as it was before it, draw for draw.
    """

    speed_mps: tuple[float, float] = (presets.S1_SPEED, 4 * presets.S1_SPEED)
    texture: tuple[int, int] = (1, 4)
    vehicles: tuple[int, int] = (0, 2)
    yaw_amplitude_deg: tuple[float, float] = (0.0, 2 * presets.PERTURBATION_DEG)
    pitch_amplitude_deg: tuple[float, float] = (0.0, 2 * presets.PERTURBATION_DEG)
    building_seed: tuple[int, int] = (0, 999)
    start_x: tuple[float, float] = (0.0, 20.0)
    baseline: tuple[float, float] | None = None
    camera_height: tuple[float, float] = (presets.CAMERA_HEIGHT, presets.CAMERA_HEIGHT)
    fov_deg: tuple[float, float] | None = None
    sun_elevation_deg: tuple[float, float] | None = None
    sun_azimuth_deg: tuple[float, float] | None = None
    vehicle_scale: tuple[float, float] = (1.0, 1.0)
    vehicle_colours: bool = False
    furniture: tuple[int, int] = (6, 16)
    vehicle_kinds: tuple[str, ...] | None = ("car", "van", "bus", "truck")
    parked: tuple[int, int] = (0, 3)
    pedestrians: tuple[int, int] = (0, 2)
    cyclists: tuple[int, int] = (0, 1)
    roads: RoadRanges = RoadRanges(layouts=LAYOUTS, crosswalks=True)
    fog: tuple[float, float] = (0.0, 0.0)
    blur: tuple[float, float] = (0.0, 0.0)
    noise: tuple[float, float] = (0.0, 0.0)
    exposure: tuple[float, float] = (0.0, 0.0)
    specular: tuple[float, float] = (0.0, 0.0)
    wet: tuple[float, float] = (0.0, 0.0)
    shadows: tuple[float, float] = (0.0, 0.0)
    dusk: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def classic(cls, **changes) -> RandomRanges:
        """The ranges with every street-content draw off (`CLASSIC_CONTENT`: no furniture, people or
        parked vehicles, box cars, the straight street): the random preset as it was before the content,
        pair for pair; `changes` then replace fields as `dataclasses.replace` does.

        Example:
            >>> RandomRanges.classic().furniture, RandomRanges.classic(vehicles=(1, 1)).vehicles
            ((0, 0), (1, 1))
        """
        return replace(cls(), **{**CLASSIC_CONTENT, **changes})

    def __post_init__(self):
        limits = {
            "texture": (1, 4),
            "vehicles": (0, MAX_VEHICLES),
            "building_seed": (0, SEED_LIMIT - 1),
            "furniture": (0, MAX_FURNITURE),
            **PEOPLE_LIMITS,
        }
        spans = {
            "speed_mps": (0.0, math.inf), "yaw_amplitude_deg": (0.0, math.inf),
            "pitch_amplitude_deg": (0.0, math.inf), "camera_height": (0.3, 10.0), "fov_deg": (10.0, 150.0),
            "sun_elevation_deg": (1.0, 90.0), "sun_azimuth_deg": (-360.0, 360.0), "vehicle_scale": (0.5, 2.0),
            **{name: (presets.FACTOR_STRENGTHS[name].low, presets.FACTOR_STRENGTHS[name].high)
               for name in RANDOM_FACTORS},
        }  # fmt: skip
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "baseline":
                if value is not None and not _is_baseline_range(value):
                    raise UserError(
                        "RandomRanges.baseline must be None (mono) or a tuple (min, max) of metres with "
                        f"0 < min <= max, got {value!r}"
                    )
                continue
            if f.name == "vehicle_colours":
                if type(value) is not bool:
                    raise UserError(f"RandomRanges.vehicle_colours must be a bool, got {value!r}")
                continue
            if f.name == "roads":
                if not isinstance(value, RoadRanges):
                    raise UserError(f"RandomRanges.roads must be a RoadRanges, got {value!r}")
                continue
            if f.name in VEHICLE_FIELDS and check_vehicle_field(f.name, value):
                continue
            if value is None and f.name in ("fov_deg", "sun_elevation_deg", "sun_azimuth_deg"):
                continue
            low, high = limits.get(f.name, spans.get(f.name, (-math.inf, math.inf)))
            integer = f.name in limits
            ok = (
                isinstance(value, tuple)
                and len(value) == 2
                and all(
                    (type(v) is int) if integer else isinstance(v, (int, float)) and not isinstance(v, bool)
                    for v in value
                )
                and low <= value[0] <= value[1] <= high
            )
            if not ok:
                kind = "ints" if integer else "numbers"
                raise UserError(
                    f"RandomRanges.{f.name} must be a tuple (min, max) of {kind} with "
                    f"{low} <= min <= max <= {high}, got {value!r}"
                )


def _is_baseline_range(value) -> bool:
    return (
        isinstance(value, tuple)
        and len(value) == 2
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        and 0 < value[0] <= value[1]
    )
