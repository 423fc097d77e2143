"""The scenes of `SyntheticDrivingDataset(preset="random")` and of `make_pair`.

`random_pair(seed, index, ranges, size)` draws one training pair's street, vehicles (how many, their size
and colour), camera speed, perturbation, height and field of view, the sun and the image-formation
factors from `RandomRanges`, as a function of (seed, index) alone; `make_pair_scene` is the tiny
two-frame scene of `torchflow.make_pair` (a ground plane and a box).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from functools import lru_cache

import torch

from torchflow.camera import Intrinsics
from torchflow.errors import UserError
from torchflow.scene import presets
from torchflow.scene.lighting import Lighting
from torchflow.scene.materials import PAINTS, Material
from torchflow.scene.primitives import box, grid
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.textures import default_textures
from torchflow.scene.trajectory import ConstantVelocity, OnboardCamera, Static
from torchflow.scene.urban import StreetLayout, street, vehicle

MOTIONS = ("forward", "rotation", "static")
MAX_VEHICLES = 6
RANDOM_FACTORS = ("fog", "blur", "noise", "exposure", "specular", "wet", "shadows", "dusk")
"""The factor strengths (`presets.FACTOR_STRENGTHS`) the random preset draws, each from the RandomRanges
field of its name, in the order of their uniforms (a new factor is appended, after a field of its name)."""
_WORLD_UNIFORMS = 4 + 2 * MAX_VEHICLES + 2 * (MAX_VEHICLES - 2)  # sun, camera, size and paint, movers
_FILM_BACK_MM = 36.0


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
        fog, blur, noise, exposure, specular, wet, shadows, dusk: ranges of the factor strengths
            (`torchflow.scene.presets.FACTOR_STRENGTHS`: fog -> Fog.density, blur -> MotionBlur.shutter,
            ...); (0, 0): off. Each is drawn for every pair.

    Vehicles beyond the first two (`vehicles` up to MAX_VEHICLES = 6) alternate between more oncoming
    cars further down the far lane and cars ahead in the camera's lane, driving the same way.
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
    fog: tuple[float, float] = (0.0, 0.0)
    blur: tuple[float, float] = (0.0, 0.0)
    noise: tuple[float, float] = (0.0, 0.0)
    exposure: tuple[float, float] = (0.0, 0.0)
    specular: tuple[float, float] = (0.0, 0.0)
    wet: tuple[float, float] = (0.0, 0.0)
    shadows: tuple[float, float] = (0.0, 0.0)
    dusk: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        limits = {"texture": (1, 4), "vehicles": (0, MAX_VEHICLES), "building_seed": (0, 2**31 - 1)}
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


@lru_cache(maxsize=32)
def _street(seed: int):
    return street(seed=seed)


@lru_cache(maxsize=16)
def _vehicle(paint: int, scale: float = 1.0):
    return vehicle(4.2 * scale, 1.8 * scale, 1.5 * scale, paint=paint)


def random_pair(
    seed: int,
    index: int,
    ranges: RandomRanges,
    size: tuple[int, int],
    frames: int = 2,
    baseline: float | None = None,
):
    """(scene, frame, meta) of pair `index` of the random preset: a function of (seed, index) alone.

    The camera is mono unless `baseline` (metres) is given or `ranges.baseline` draws one (not both); a
    drawn baseline is the next uniform after the vector of the other draws, which it leaves as they were.

    The scene holds `frames` frames from `frame` on (num_frames = frame + frames): 2 for a pair, N for
    a clip of N frames; the draws do not depend on it, so sample `index` of every clip length starts
    with the same pair.

    Every draw comes from fixed-length vectors of uniforms from a torch.Generator seeded by
    (seed, index), so no parameter's draw depends on another's value: the paper's world (12), the
    baseline (1, drawn whether used or not), then the rest of the world (sun, camera height and field of
    view, each vehicle's size and paint, the movers of vehicles 3-6) and the factors (`RANDOM_FACTORS`).
    A range at its default leaves the scene as it was before that range existed.

    torch's CPU generator keeps only 32 bits of its seed, so the two are folded into
    index + seed · 0x9E3779B1 (mod 2**32): within one seed every index < 2**32 has its own stream;
    seeds s and s' share streams only at indices offset by (s' - s) · 0x9E3779B1 mod 2**32
    (for s' = s + 1, ~2.65e9).
    """
    if type(frames) is not int or frames < 2:
        raise UserError(f"frames must be an int >= 2, got {frames!r}")
    gen = torch.Generator().manual_seed((index + seed * 0x9E3779B1) % 2**32)
    u = torch.rand(12, generator=gen, dtype=torch.float64).tolist()
    drawn_baseline = float(torch.rand(1, generator=gen, dtype=torch.float64))
    world = torch.rand(_WORLD_UNIFORMS, generator=gen, dtype=torch.float64).tolist()
    factor_u = torch.rand(len(RANDOM_FACTORS), generator=gen, dtype=torch.float64).tolist()
    if ranges.baseline is not None:
        if baseline is not None:
            raise UserError(
                "give either baseline or RandomRanges.baseline (a range to draw it from), not both"
            )
        low, high = ranges.baseline
        baseline = low + (high - low) * drawn_baseline

    def uniform(bounds, x):
        return bounds[0] + (bounds[1] - bounds[0]) * x

    def integer(bounds, x):
        return min(bounds[0] + int(x * (bounds[1] - bounds[0] + 1)), bounds[1])

    speed = uniform(ranges.speed_mps, u[0])
    texture, vehicles = integer(ranges.texture, u[1]), integer(ranges.vehicles, u[2])
    yaw, pitch = uniform(ranges.yaw_amplitude_deg, u[3]), uniform(ranges.pitch_amplitude_deg, u[4])
    buildings, start_x = integer(ranges.building_seed, u[5]), uniform(ranges.start_x, u[6])
    frame = integer((0, presets.PERTURBATION_PERIOD_FRAMES - 1), u[7])  # phase of the perturbation
    lane = StreetLayout().half_road / 2
    objects = [SceneObject("street", _street(buildings), 0)]
    movers = [
        ConstantVelocity(
            start=(start_x + uniform((15.0, 40.0), u[8]), lane, 0.0),
            velocity=(-uniform((3.0, 10.0), u[9]), 0.0, 0.0),
            yaw_deg=180.0,
        ),
        ConstantVelocity(
            start=(StreetLayout().cross_x - 2.0, uniform((5.0, 12.0), u[10]), 0.0),
            velocity=(0.0, -uniform((2.0, 6.0), u[11]), 0.0),
            yaw_deg=-90.0,
        ),
    ]
    movers += _more_movers(start_x, lane, world[4 + 2 * MAX_VEHICLES :], uniform)
    scales, paints = world[4 : 4 + MAX_VEHICLES], world[4 + MAX_VEHICLES : 4 + 2 * MAX_VEHICLES]
    for k in range(vehicles):
        name = ("oncoming", "crossing")[k] if k < 2 else f"vehicle-{k + 1}"
        paint = (
            PAINTS[min(int(paints[k] * len(PAINTS)), len(PAINTS) - 1)]
            if ranges.vehicle_colours
            else PAINTS[k % 2]
        )
        mesh = _vehicle(int(paint), uniform(ranges.vehicle_scale, scales[k]))
        objects.append(SceneObject(name, mesh, k + 1, movers[k]))
    camera = OnboardCamera(
        start=(start_x, -lane, uniform(ranges.camera_height, world[2])),
        speed=speed,
        yaw_amplitude_deg=yaw,
        pitch_amplitude_deg=pitch,
        period_s=presets.PERTURBATION_PERIOD_FRAMES / presets.FPS,
    )
    height, width = size
    meta = {
        "sequence": f"random-{seed}-{index}",
        "frame": frame,
        "speed": speed / presets.S1_SPEED,
        "texture": texture,
        "complex": vehicles > 0,
    }
    if baseline is not None:
        meta["baseline"] = float(baseline)
    if ranges.fov_deg is None:
        intrinsics = presets.paper_intrinsics(width=width, height=height)
    else:
        fov = math.radians(uniform(ranges.fov_deg, world[3]))
        focal_mm = _FILM_BACK_MM / 2 / math.tan(fov / 2)
        intrinsics = Intrinsics.from_focal_length(focal_mm, _FILM_BACK_MM, width=width, height=height)
    strengths = {
        name: uniform(getattr(ranges, name), x)
        for name, x in zip(RANDOM_FACTORS, factor_u, strict=True)
        if getattr(ranges, name) != (0.0, 0.0)
    }
    scene_meta = {"speed": meta["speed"], "texture": texture, "complex": vehicles > 0, "speed_mps": speed}
    if strengths:
        meta["factors"] = scene_meta["factors"] = dict(strengths)
    scene = Scene(
        objects=tuple(objects),
        camera=CameraRig(intrinsics, camera, baseline),
        num_frames=frame + frames,
        fps=presets.FPS,
        name=meta["sequence"],
        meta=scene_meta,
        textures=default_textures(texture),
        lighting=_sun(ranges, world[0], world[1], uniform),
    )
    return presets.apply_strengths(scene, strengths), frame, meta


def _sun(ranges: RandomRanges, x_elevation: float, x_azimuth: float, uniform) -> Lighting:
    """The default lighting, with the sun drawn where RandomRanges gives its elevation or azimuth."""
    default = Lighting()
    if ranges.sun_elevation_deg is None and ranges.sun_azimuth_deg is None:
        return default
    x, y, z = default.sun_direction
    elevation, azimuth = math.atan2(z, math.hypot(x, y)), math.atan2(y, x)
    if ranges.sun_elevation_deg is not None:
        elevation = math.radians(uniform(ranges.sun_elevation_deg, x_elevation))
    if ranges.sun_azimuth_deg is not None:
        azimuth = math.radians(uniform(ranges.sun_azimuth_deg, x_azimuth))
    direction = (
        math.cos(elevation) * math.cos(azimuth),
        math.cos(elevation) * math.sin(azimuth),
        math.sin(elevation),
    )
    return replace(default, sun_direction=direction)


def _more_movers(start_x: float, lane: float, u: list[float], uniform) -> list[ConstantVelocity]:
    """The trajectories of vehicles 3 .. MAX_VEHICLES: even ones oncoming in the far lane beyond the first
    oncoming car's range, odd ones ahead in the camera's lane driving away; 12 m apart in each lane."""
    movers = []
    for j in range(MAX_VEHICLES - 2):
        slot, a, b = j // 2, u[2 * j], u[2 * j + 1]
        if j % 2 == 0:
            start = (start_x + 45.0 + 12.0 * slot + uniform((0.0, 8.0), a), lane, 0.0)
            movers.append(
                ConstantVelocity(start=start, velocity=(-uniform((3.0, 10.0), b), 0.0, 0.0), yaw_deg=180.0)
            )
        else:
            start = (start_x + 10.0 + 12.0 * slot + uniform((0.0, 8.0), a), -lane, 0.0)
            movers.append(ConstantVelocity(start=start, velocity=(uniform((2.0, 8.0), b), 0.0, 0.0)))
    return movers


def make_pair_scene(size: tuple[int, int] = (64, 64), motion: str = "forward", seed: int = 0) -> Scene:
    """The two-frame scene of `make_pair`: a textured ground plane and a box, camera 1.5 m above ground;
    its meta "speed" is 1 for "forward", else 0.

    Args:
        size: (H, W) of the camera (the paper's lens).
        motion: "forward" (0.5 m along the view), "rotation" (camera yaw and pitch of up to 1°, no
            translation) or "static" (nothing moves: the flow is exactly 0).
        seed: places the box (3-6 m ahead, up to 1 m to either side).
    """
    if motion not in MOTIONS:
        raise UserError(f"motion must be one of {MOTIONS}, got {motion!r}")
    height, width = size
    gen = torch.Generator().manual_seed(seed)
    ahead, side = (torch.rand(2, generator=gen, dtype=torch.float64) * torch.tensor([3.0, 2.0])).tolist()
    ground = grid((-2.0, -20.0, 0.0), (60.0, 0.0, 0.0), (0.0, 40.0, 0.0), 4, 4, Material.ROAD)
    cube = box((3.0 + ahead, side - 1.0, 0.5), (1.0, 1.0, 1.0), Material.FACADE)
    fps = 24.0
    speed = {"forward": 0.5 * fps, "rotation": 0.0, "static": 0.0}[motion]
    amplitude = 1.0 if motion == "rotation" else 0.0
    camera = OnboardCamera(
        start=(0.0, 0.0, 1.5),
        speed=speed,
        yaw_amplitude_deg=amplitude,
        pitch_amplitude_deg=amplitude,
        period_s=8 / fps,
    )
    return Scene(
        objects=(SceneObject("ground", ground, 0, Static()), SceneObject("box", cube, 1, Static())),
        camera=CameraRig(presets.paper_intrinsics(width=width, height=height), camera),
        num_frames=2,
        fps=fps,
        name=f"make_pair-{motion}",
        meta={"speed": 1 if motion == "forward" else 0, "texture": 1, "complex": False},
        textures=default_textures(1),
    )
