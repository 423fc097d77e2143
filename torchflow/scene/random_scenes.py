"""The scenes of `SyntheticDrivingDataset(preset="random")` and of `make_pair`.

`random_pair(seed, index, ranges, size)` draws one training pair's street, vehicles (how many, their size
and colour), camera speed, perturbation, height and field of view, the sun and the image-formation
factors from `RandomRanges`, as a function of (seed, index) alone; `make_pair_scene` is the tiny
two-frame scene of `torchflow.make_pair` (a ground plane and a box).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch

from torchflow.arguments import check_seed
from torchflow.camera import Intrinsics
from torchflow.errors import UserError
from torchflow.scene import presets
from torchflow.scene.lighting import Lighting
from torchflow.scene.materials import PAINTS, Material
from torchflow.scene.primitives import box, grid
from torchflow.scene.random_furniture import street_furniture
from torchflow.scene.random_people import street_people
from torchflow.scene.random_ranges import MAX_VEHICLES, RANDOM_FACTORS, RandomRanges
from torchflow.scene.random_roads import draw_road, on_layout, road_mesh, sidewalk_breaks
from torchflow.scene.random_vehicles import box_car, street_vehicles
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.textures import default_textures
from torchflow.scene.trajectory import ConstantVelocity, OnboardCamera, Static
from torchflow.scene.urban import StreetLayout

__all__ = [
    "LANE",
    "MAX_VEHICLES",
    "MOTIONS",
    "RANDOM_FACTORS",
    "PairDraws",
    "RandomRanges",
    "make_pair_scene",
    "random_pair",
]

MOTIONS = ("forward", "rotation", "static")
_WORLD_UNIFORMS = 4 + 2 * MAX_VEHICLES + 2 * (MAX_VEHICLES - 2)  # sun, camera, size and paint, movers
LANE = StreetLayout().half_road / 2
"""The distance of each lane's centre from the road's centre line, metres."""


@dataclass(frozen=True)
class PairDraws:
    """The uniforms in [0, 1) of one random pair, named by what each decides.

    `take` draws them from a torch.Generator seeded by (seed, index) as four fixed-length vectors, in
    this order, so that no parameter's draw depends on another's value and a new draw is appended
    without moving the old ones: the paper's world (speed .. crossing_speed, 12), the baseline (1, drawn
    whether used or not), the rest of the world (sun .. movers) and the factors (`RANDOM_FACTORS`).

    Attributes:
        speed, texture, vehicles, yaw, pitch: the camera's speed, the road texture, the number of
            vehicles and the perturbation's yaw and pitch amplitudes.
        buildings, start_x, phase: the building seed, the camera's start along the road and the frame
            (the phase of the perturbation) the pair starts at.
        oncoming_ahead, oncoming_speed: where ahead of the camera the oncoming car starts, its speed.
        crossing_side, crossing_speed: how far out on the cross road the crossing car starts, its speed.
        baseline: the stereo baseline, within `RandomRanges.baseline`.
        sun_elevation, sun_azimuth, camera_height, fov: the sun, the camera's height and field of view.
        vehicle_scales, vehicle_paints: the size and the paint of each vehicle (MAX_VEHICLES each).
        movers: two per vehicle 3 .. MAX_VEHICLES: where it starts and its speed (`_more_movers`).
        factors: one per factor strength of `RANDOM_FACTORS`, in that order.
    """

    speed: float
    texture: float
    vehicles: float
    yaw: float
    pitch: float
    buildings: float
    start_x: float
    phase: float
    oncoming_ahead: float
    oncoming_speed: float
    crossing_side: float
    crossing_speed: float
    baseline: float
    sun_elevation: float
    sun_azimuth: float
    camera_height: float
    fov: float
    vehicle_scales: tuple[float, ...]
    vehicle_paints: tuple[float, ...]
    movers: tuple[float, ...]
    factors: tuple[float, ...]

    @classmethod
    def take(cls, seed: int, index: int) -> PairDraws:
        """The draws of pair `index` of `seed`.

        torch's CPU generator keeps only 32 bits of its seed, so the two are folded into
        index + seed · 0x9E3779B1 (mod 2**32): within one seed every index < 2**32 has its own stream;
        seeds s and s' share streams only at indices offset by (s' - s) · 0x9E3779B1 mod 2**32
        (for s' = s + 1, ~2.65e9).
        """
        gen = torch.Generator().manual_seed((index + seed * 0x9E3779B1) % 2**32)
        paper = torch.rand(12, generator=gen, dtype=torch.float64).tolist()
        baseline = float(torch.rand(1, generator=gen, dtype=torch.float64))
        world = torch.rand(_WORLD_UNIFORMS, generator=gen, dtype=torch.float64).tolist()
        factors = torch.rand(len(RANDOM_FACTORS), generator=gen, dtype=torch.float64).tolist()
        n = MAX_VEHICLES
        return cls(
            *paper,
            baseline,
            *world[:4],
            vehicle_scales=tuple(world[4 : 4 + n]),
            vehicle_paints=tuple(world[4 + n : 4 + 2 * n]),
            movers=tuple(world[4 + 2 * n :]),
            factors=tuple(factors),
        )


def _content_materials(ranges: RandomRanges) -> tuple[Material, ...]:
    """The street content's materials the ranges may place (trees' FOLIAGE with any furniture): every
    pair of the ranges gets their textures, so a dataset's pairs share one texture atlas per road level."""
    return (Material.FOLIAGE,) if ranges.furniture != (0, 0) else ()


def _uniform(bounds, x: float) -> float:
    """The number at `x` in [0, 1) of the inclusive range `bounds` (min, max)."""
    return bounds[0] + (bounds[1] - bounds[0]) * x


def _integer(bounds, x: float) -> int:
    """The int at `x` in [0, 1) of the inclusive range `bounds` (min, max), each equally likely."""
    return min(bounds[0] + int(x * (bounds[1] - bounds[0] + 1)), bounds[1])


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
    drawn baseline is its own uniform after the paper's world's, which it leaves as they were.

    The scene holds `frames` frames from `frame` on (num_frames = frame + frames): 2 for a pair, N for
    a clip of N frames; the draws do not depend on it, so sample `index` of every clip length starts
    with the same pair.

    Every draw is a named uniform of `PairDraws.take(seed, index)`, but the furniture's (its own generator,
    `street_furniture`). A range at its default leaves the scene as it was before that range existed.

    Args:
        seed: an int in [0, 2**31) (`torchflow.arguments.check_seed`).
        index: the pair, an int >= 0.
        ranges: what is drawn, and from where.
        size: (H, W) of the images.
        frames: frames of the scene from `frame` on, an int >= 2.
        baseline: a fixed stereo baseline in metres, or None.
    """
    check_seed(seed)
    if type(frames) is not int or frames < 2:
        raise UserError(f"frames must be an int >= 2, got {frames!r}")
    draws = PairDraws.take(seed, index)
    if ranges.baseline is not None:
        if baseline is not None:
            raise UserError(
                "give either baseline or RandomRanges.baseline (a range to draw it from), not both"
            )
        baseline = _uniform(ranges.baseline, draws.baseline)
    speed = _uniform(ranges.speed_mps, draws.speed)
    texture, vehicles = _integer(ranges.texture, draws.texture), _integer(ranges.vehicles, draws.vehicles)
    start_x = _uniform(ranges.start_x, draws.start_x)
    frame = _integer((0, presets.PERTURBATION_PERIOD_FRAMES - 1), draws.phase)  # phase of the perturbation
    buildings, road = _integer(ranges.building_seed, draws.buildings), draw_road(seed, index, ranges.roads)
    objects = [SceneObject("street", road_mesh(road, buildings), 0)]
    objects += _vehicles(draws, ranges, start_x, vehicles)
    if ranges.furniture != (0, 0):
        breaks = sidewalk_breaks(road)
        objects += street_furniture(seed, index, ranges.furniture, start_x, len(objects), breaks)
    objects = street_vehicles(objects, seed, index, ranges, start_x, vehicles)
    objects += street_people(seed, index, ranges, start_x, len(objects))
    camera = OnboardCamera(
        start=(start_x, -LANE, _uniform(ranges.camera_height, draws.camera_height)),
        speed=speed,
        yaw_amplitude_deg=_uniform(ranges.yaw_amplitude_deg, draws.yaw),
        pitch_amplitude_deg=_uniform(ranges.pitch_amplitude_deg, draws.pitch),
        period_s=presets.PERTURBATION_PERIOD_FRAMES / presets.FPS,
    )
    objects, camera = on_layout(road, objects, camera)  # the camera drives the drawn layout's route
    meta = {
        "sequence": f"random-{seed}-{index}",
        "frame": frame,
        "speed": speed / presets.S1_SPEED,
        "texture": texture,
        "complex": vehicles > 0,
    }
    if baseline is not None:
        meta["baseline"] = float(baseline)
    strengths = {
        name: _uniform(getattr(ranges, name), x)
        for name, x in zip(RANDOM_FACTORS, draws.factors, strict=True)
        if getattr(ranges, name) != (0.0, 0.0)
    }
    scene_meta = {"speed": meta["speed"], "texture": texture, "complex": vehicles > 0, "speed_mps": speed}
    if strengths:
        meta["factors"] = scene_meta["factors"] = dict(strengths)
    scene = Scene(
        objects=tuple(objects),
        camera=CameraRig(_intrinsics(ranges, draws, size), camera, baseline),
        num_frames=frame + frames,
        fps=presets.FPS,
        name=meta["sequence"],
        meta=scene_meta,
        textures=default_textures(texture, objects=objects, materials=_content_materials(ranges)),
        lighting=_sun(ranges, draws),
    )
    return presets.apply_strengths(scene, strengths), frame, meta


def _vehicles(draws: PairDraws, ranges: RandomRanges, start_x: float, count: int) -> list[SceneObject]:
    """The first `count` vehicles: the oncoming car, the crossing car, then `_more_movers`' ones."""
    movers = [
        ConstantVelocity(
            start=(start_x + _uniform((15.0, 40.0), draws.oncoming_ahead), LANE, 0.0),
            velocity=(-_uniform((3.0, 10.0), draws.oncoming_speed), 0.0, 0.0),
            yaw_deg=180.0,
        ),
        ConstantVelocity(
            start=(StreetLayout().cross_x - 2.0, _uniform((5.0, 12.0), draws.crossing_side), 0.0),
            velocity=(0.0, -_uniform((2.0, 6.0), draws.crossing_speed), 0.0),
            yaw_deg=-90.0,
        ),
    ]
    movers += _more_movers(start_x, draws.movers)
    objects = []
    for k in range(count):
        name = ("oncoming", "crossing")[k] if k < 2 else f"vehicle-{k + 1}"
        paint = (
            PAINTS[min(int(draws.vehicle_paints[k] * len(PAINTS)), len(PAINTS) - 1)]
            if ranges.vehicle_colours
            else PAINTS[k % 2]
        )
        mesh = box_car(int(paint), _uniform(ranges.vehicle_scale, draws.vehicle_scales[k]))
        objects.append(SceneObject(name, mesh, k + 1, movers[k]))
    return objects


def _intrinsics(ranges: RandomRanges, draws: PairDraws, size: tuple[int, int]) -> Intrinsics:
    """The paper's camera, or a lens on the paper's film back giving the drawn field of view."""
    if ranges.fov_deg is None:
        return presets.paper_intrinsics(size)
    fov = math.radians(_uniform(ranges.fov_deg, draws.fov))
    focal_mm = presets.FILM_BACK_MM / 2 / math.tan(fov / 2)
    return Intrinsics.from_focal_length(focal_mm, presets.FILM_BACK_MM, size=size)


def _sun(ranges: RandomRanges, draws: PairDraws) -> Lighting:
    """The default lighting, with the sun drawn where RandomRanges gives its elevation or azimuth."""
    default = Lighting()
    if ranges.sun_elevation_deg is None and ranges.sun_azimuth_deg is None:
        return default
    x, y, z = default.sun_direction
    elevation, azimuth = math.atan2(z, math.hypot(x, y)), math.atan2(y, x)
    if ranges.sun_elevation_deg is not None:
        elevation = math.radians(_uniform(ranges.sun_elevation_deg, draws.sun_elevation))
    if ranges.sun_azimuth_deg is not None:
        azimuth = math.radians(_uniform(ranges.sun_azimuth_deg, draws.sun_azimuth))
    direction = (
        math.cos(elevation) * math.cos(azimuth),
        math.cos(elevation) * math.sin(azimuth),
        math.sin(elevation),
    )
    return replace(default, sun_direction=direction)


def _more_movers(start_x: float, u: tuple[float, ...]) -> list[ConstantVelocity]:
    """The trajectories of vehicles 3 .. MAX_VEHICLES: even ones oncoming in the far lane beyond the first
    oncoming car's range, odd ones ahead in the camera's lane driving away; 12 m apart in each lane."""
    movers = []
    for j in range(MAX_VEHICLES - 2):
        slot, a, b = j // 2, u[2 * j], u[2 * j + 1]
        if j % 2 == 0:
            start = (start_x + 45.0 + 12.0 * slot + _uniform((0.0, 8.0), a), LANE, 0.0)
            movers.append(
                ConstantVelocity(start=start, velocity=(-_uniform((3.0, 10.0), b), 0.0, 0.0), yaw_deg=180.0)
            )
        else:
            start = (start_x + 10.0 + 12.0 * slot + _uniform((0.0, 8.0), a), -LANE, 0.0)
            movers.append(ConstantVelocity(start=start, velocity=(_uniform((2.0, 8.0), b), 0.0, 0.0)))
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
        camera=CameraRig(presets.paper_intrinsics(size), camera),
        num_frames=2,
        fps=fps,
        name=f"make_pair-{motion}",
        meta={"speed": 1 if motion == "forward" else 0, "texture": 1, "complex": False},
        textures=default_textures(1),
    )
