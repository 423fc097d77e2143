"""The scenes of `SyntheticDrivingDataset(preset="random")` and of `make_pair`.

`random_pair(seed, index, ranges, size)` draws one training pair's street, vehicles, camera speed and
perturbation from `RandomRanges`, as a function of (seed, index) alone; `make_pair_scene` is the tiny
two-frame scene of `torchflow.make_pair` (a ground plane and a box).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import lru_cache

import torch

from torchflow.errors import UserError
from torchflow.scene import presets
from torchflow.scene.materials import Material
from torchflow.scene.primitives import box, grid
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.textures import default_textures
from torchflow.scene.trajectory import ConstantVelocity, OnboardCamera, Static
from torchflow.scene.urban import StreetLayout, street, vehicle

MOTIONS = ("forward", "rotation", "static")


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
    """

    speed_mps: tuple[float, float] = (presets.S1_SPEED, 4 * presets.S1_SPEED)
    texture: tuple[int, int] = (1, 4)
    vehicles: tuple[int, int] = (0, 2)
    yaw_amplitude_deg: tuple[float, float] = (0.0, 2 * presets.PERTURBATION_DEG)
    pitch_amplitude_deg: tuple[float, float] = (0.0, 2 * presets.PERTURBATION_DEG)
    building_seed: tuple[int, int] = (0, 999)
    start_x: tuple[float, float] = (0.0, 20.0)
    baseline: tuple[float, float] | None = None

    def __post_init__(self):
        limits = {"texture": (1, 4), "vehicles": (0, 2), "building_seed": (0, 2**31 - 1)}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "baseline":
                if value is not None and not _is_baseline_range(value):
                    raise UserError(
                        "RandomRanges.baseline must be None (mono) or a tuple (min, max) of metres with "
                        f"0 < min <= max, got {value!r}"
                    )
                continue
            low, high = limits.get(f.name, (-math.inf, math.inf))
            if f.name in ("speed_mps", "yaw_amplitude_deg", "pitch_amplitude_deg"):
                low = 0.0
            integer = f.name in limits
            ok = (
                isinstance(value, tuple)
                and len(value) == 2
                and all((type(v) is int) if integer else isinstance(v, (int, float)) for v in value)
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


@lru_cache(maxsize=2)
def _vehicle(paint: int):
    return vehicle(paint=paint)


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

    Every draw comes from one fixed-length vector of uniforms from a torch.Generator seeded by
    (seed, index), so no parameter's draw depends on another's value. torch's CPU generator keeps only
    32 bits of its seed, so the two are folded into index + seed · 0x9E3779B1 (mod 2**32): within one
    seed every index < 2**32 has its own stream; seeds s and s' share streams only at indices offset by
    (s' - s) · 0x9E3779B1 mod 2**32 (for s' = s + 1, ~2.65e9).
    """
    if type(frames) is not int or frames < 2:
        raise UserError(f"frames must be an int >= 2, got {frames!r}")
    gen = torch.Generator().manual_seed((index + seed * 0x9E3779B1) % 2**32)
    u = torch.rand(12, generator=gen, dtype=torch.float64).tolist()
    if ranges.baseline is not None:
        if baseline is not None:
            raise UserError(
                "give either baseline or RandomRanges.baseline (a range to draw it from), not both"
            )
        low, high = ranges.baseline
        baseline = low + (high - low) * float(torch.rand(1, generator=gen, dtype=torch.float64))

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
    for k, (name, paint) in enumerate(
        (("oncoming", Material.PAINT), ("crossing", Material.PAINT_2))[:vehicles]
    ):
        objects.append(SceneObject(name, _vehicle(int(paint)), k + 1, movers[k]))
    camera = OnboardCamera(
        start=(start_x, -lane, presets.CAMERA_HEIGHT),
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
    scene = Scene(
        objects=tuple(objects),
        camera=CameraRig(presets.paper_intrinsics(width=width, height=height), camera, baseline),
        num_frames=frame + frames,
        fps=presets.FPS,
        name=meta["sequence"],
        meta={"speed": meta["speed"], "texture": texture, "complex": vehicles > 0, "speed_mps": speed},
        textures=default_textures(texture),
    )
    return scene, frame, meta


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
