"""The paper's sequences (Onkarappa & Sappa, Table 1): four speeds × four road textures, plain and complex.

- Speeds S1-S4: the per-frame displacement of the on-board camera is 1×, 2×, 3× and 4× that of S1, over
  the same distance, giving 40, 20, 13 and 10 frames.
- Textures T1-T4: four road textures of increasing contrast on the same geometry (they only change the
  images, never the flow).
- Complex sequences: 10 frames, two independently moving vehicles (one oncoming in the opposite lane,
  one coming out of the cross road) and a camera yaw and pitch perturbation of ±0.25°.
- Camera: 640×480, 35 mm lens on a 36 mm wide film back (fx = fy ≈ 622.2 px; the paper does not state the
  sensor size), 24 fps, 1.5 m above the right-hand lane, looking down the road.
- Stereo (not in the paper): `baseline=` adds a rectified right camera that many metres to the right of
  the paper's camera (KITTI's rig is 0.54 m, `KITTI_BASELINE`); by default the camera is mono.
- Factors (not in the paper, its future work): keyword strengths set image-formation factors on any
  sequence, `paper_sequence("S4T4", fog=0.02, exposure=0.5)` (`FACTOR_STRENGTHS` gives the record and
  field each keyword sets), and `FACTOR_SEQUENCES` names sequences with one factor at a set level
  ("S4T4+fog"). A factor changes images only: the ground truth is the base sequence's, bit for bit.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, replace

from torchflow.camera import Intrinsics
from torchflow.errors import UserError
from torchflow.scene.lighting import Lighting
from torchflow.scene.materials import Material
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.textures import default_textures
from torchflow.scene.trajectory import ConstantVelocity, OnboardCamera
from torchflow.scene.urban import street, vehicle

FPS = 24.0
S1_SPEED = 1.8  # m/s: 0.075 m per frame; gives the paper's 8.3 px maximum displacement at S1
FRAMES = {1: 40, 2: 20, 3: 13, 4: 10}
COMPLEX_FRAMES = 10
PERTURBATION_DEG = 0.25
PERTURBATION_PERIOD_FRAMES = 10
CAMERA_HEIGHT = 1.5
KITTI_BASELINE = 0.54  # m, the KITTI stereo rig's baseline

# The paper's Table 2: NRMSE of the back-warped first pair of four sequences.
PAPER_NRMSE = {"S1T1": 0.0079, "S4T4": 0.0089, "complex-S1T1": 0.0100, "complex-S4T4": 0.0115}

PAPER_SEQUENCES: tuple[str, ...] = tuple(
    [f"S{s}T{t}" for s in range(1, 5) for t in range(1, 5)]
    + [f"complex-S{s}T{t}" for s in range(1, 5) for t in range(1, 5)]
)

_NAME = re.compile(r"^(complex-)?S([1-4])T([1-4])$")


DUSK_HOUR = 18.0  # the time of day of dusk=1: the sun ~8° above the horizon (`daylight`)


def daylight(hour: float) -> Lighting:
    """The lighting at `hour` (local solar time, 5.5-18.5) of a simple day over the street.

    The sun rises in the east (world -y) at 5.5 h, culminates at 65° elevation at 12 h and sets in the
    west (+y) at 18.5 h: elevation e = 65° · sin(π (hour - 5.5) / 13), azimuth swinging from -y through
    +x (down the road) to +y. With s = sin e: sun = 0.65 · min(1, s / sin 50°), ambient = 0.15 + 0.2 · s,
    the light's colour warms as the sun lowers (G 1 - 0.25 (1 - s)², B 1 - 0.55 (1 - s)²) and the sky
    darkens from the default gradient towards a dusk one.
    """
    if isinstance(hour, bool) or not isinstance(hour, (int, float)) or not 5.5 <= hour <= 18.5:
        raise UserError(f"hour must be a number of hours in [5.5, 18.5], got {hour!r}")
    phase = (hour - 5.5) / 13.0
    elevation = math.radians(65.0) * math.sin(math.pi * phase)
    azimuth = math.pi * (phase - 0.5)  # 0 at noon: the sun down the road (+x)
    s = math.sin(elevation)
    direction = (
        math.cos(elevation) * math.cos(azimuth),
        math.cos(elevation) * math.sin(azimuth),
        max(s, 1e-3),
    )
    low = (1.0 - s) ** 2
    default = Lighting()
    dusk_horizon, dusk_zenith = (0.85, 0.55, 0.35), (0.25, 0.3, 0.5)
    return Lighting(
        sun_direction=direction,
        sun=0.65 * min(1.0, s / math.sin(math.radians(50.0))),
        ambient=0.15 + 0.2 * s,
        sky_horizon=_lerp(default.sky_horizon, dusk_horizon, low),
        sky_zenith=_lerp(default.sky_zenith, dusk_zenith, low),
        colour=(1.0, 1.0 - 0.25 * low, 1.0 - 0.55 * low),
    )


def _lerp(a, b, w: float):
    if isinstance(a, tuple):
        return tuple(x + (y - x) * w for x, y in zip(a, b, strict=True))
    return a + (b - a) * w


def _dusk(scene: Scene, level: float) -> Scene:
    """The scene's lighting blended towards `daylight(DUSK_HOUR)` by `level` (0: unchanged, 1: dusk)."""
    if level == 0:
        return scene
    light, dusk = scene.lighting, daylight(DUSK_HOUR)
    blended = {
        name: _lerp(getattr(light, name), getattr(dusk, name), level)
        for name in ("sun_direction", "sun", "ambient", "sky_horizon", "sky_zenith", "colour")
    }
    return replace(scene, lighting=Lighting(**blended))


def _set(record: str, **fields_of) -> Callable[[Scene, float], Scene]:
    """A setter of some fields of the factor `record` of a scene, each a function of the strength."""

    def apply(scene: Scene, level: float) -> Scene:
        current = getattr(scene.factors, record)
        return scene.with_factors(**{record: replace(current, **{k: f(level) for k, f in fields_of.items()})})

    return apply


def _shadows(scene: Scene, level: float) -> Scene:
    """Shadows on at strength `level` > 0 (a shadowed point keeps 1 - level of the sun's term); 0: off."""
    current = scene.factors.shadows
    changed = (
        replace(current, enabled=False) if level == 0 else replace(current, enabled=True, darkness=1 - level)
    )
    return scene.with_factors(shadows=changed)


@dataclass(frozen=True)
class FactorStrength:
    """One keyword strength of `paper_sequence`: what it sets and the values it takes.

    Attributes:
        sets: the record and field(s) it sets, in words (for documentation and reports).
        low, high: the strengths accepted (inclusive).
        apply: (scene, strength) -> the scene with that strength set.
    """

    sets: str
    low: float
    high: float
    apply: Callable[[Scene, float], Scene]


FACTOR_STRENGTHS: dict[str, FactorStrength] = {
    "fog": FactorStrength("Fog.density (extinction per metre)", 0.0, 1.0, _set("fog", density=float)),
    "blur": FactorStrength("MotionBlur.shutter (fraction of the frame period)", 0.0, 1.0,
                           _set("motion_blur", shutter=float)),
    "noise": FactorStrength("Sensor.read = noise, Sensor.shot = 2 noise² (equal at mid grey)", 0.0, 1.0,
                            _set("sensor", read=float, shot=lambda x: 2.0 * x * x)),
    "exposure": FactorStrength("LightChange.exposure_per_frame (stops a frame)", -8.0, 8.0,
                               _set("light_change", exposure_per_frame=float)),
    "specular": FactorStrength("Materials.specular (car paint and glass)", 0.0, 10.0,
                               _set("materials", specular=float)),
    "wet": FactorStrength("Materials.wet_road (0 dry .. 1 wet)", 0.0, 1.0, _set("materials", wet_road=float)),
    "shadows": FactorStrength("Shadows.enabled = shadows > 0, Shadows.darkness = 1 - shadows", 0.0, 1.0,
                              _shadows),
    "dusk": FactorStrength("Lighting, blended from the scene's towards daylight(DUSK_HOUR)", 0.0, 1.0, _dusk),
    "hour": FactorStrength("Lighting = daylight(hour), the time of day in hours", 5.5, 18.5,
                           lambda scene, hour: replace(scene, lighting=daylight(hour))),
}  # fmt: skip
"""Keyword strengths of `paper_sequence`: name -> what it sets and the values it takes."""

FACTOR_SEQUENCES: dict[str, dict[str, float]] = {
    "S4T4+fog": {"fog": 0.02},
    "S4T4+blur": {"blur": 0.5},
    "S4T4+noise": {"noise": 0.02},
    "S4T4+dusk": {"dusk": 1.0},
    "complex-S4T4+shadows": {"shadows": 1.0},
    "S1T1+specular": {"specular": 0.5, "wet": 0.5},
}
"""Named factor sequences: name -> the strengths (`FACTOR_STRENGTHS`) set on its base sequence, the part
of the name before "+". Fog 0.02 /m: a visibility (5 % contrast) of ~150 m; blur 0.5: film's 180° shutter;
noise 0.02: read noise of 2 % of full scale; dusk 1: the light of 18 h; shadows 1: full sun shadows;
specular 0.5 on car paint and glass with a half-wet road (S1T1 has no cars: its specular surface is the
road)."""


def apply_strengths(scene: Scene, strengths: dict[str, float]) -> Scene:
    """`scene` with each keyword strength of `FACTOR_STRENGTHS` set, in that table's order.

    Raises:
        UserError: an unknown name, a strength that is not a number in its range, or both dusk and hour.
    """
    unknown = sorted(set(strengths) - set(FACTOR_STRENGTHS))
    if unknown:
        raise UserError(f"unknown factor strength {unknown}; choose from {sorted(FACTOR_STRENGTHS)}")
    if "dusk" in strengths and "hour" in strengths:
        raise UserError("give either dusk (a blend towards dusk) or hour (the time of day), not both")
    for name, strength in FACTOR_STRENGTHS.items():
        if name not in strengths:
            continue
        level = strengths[name]
        if (
            isinstance(level, bool)
            or not isinstance(level, (int, float))
            or not strength.low <= level <= strength.high
        ):
            raise UserError(
                f"{name} must be a number in [{strength.low}, {strength.high}] ({strength.sets}), "
                f"got {level!r}"
            )
        scene = strength.apply(scene, float(level))
    return scene


def paper_intrinsics(*, width: int = 640, height: int = 480) -> Intrinsics:
    """The paper's camera: 35 mm focal length on a 36 mm film back, at the given image size."""
    return Intrinsics.from_focal_length(35.0, 36.0, width=width, height=height)


def paper_sequence(
    name: str,
    *,
    width: int = 640,
    height: int = 480,
    seed: int = 0,
    baseline: float | None = None,
    **strengths: float,
) -> Scene:
    """The scene of one of the paper's sequences, e.g. "S1T1" or "complex-S4T4" (see PAPER_SEQUENCES),
    or of a factor sequence on one of them, e.g. "S4T4+fog" (see FACTOR_SEQUENCES).

    Args:
        name: the sequence.
        width, height: the image size (the paper's lens and film back at that size).
        seed: draws the buildings.
        baseline: None for the paper's mono camera, else a stereo rig of this baseline in metres (> 0).
        strengths: factor strengths by keyword (`FACTOR_STRENGTHS`), over a factor sequence's own:
            fog -> Fog.density, blur -> MotionBlur.shutter, noise -> Sensor.read (and shot = 2 noise²),
            exposure -> LightChange.exposure_per_frame, specular -> Materials.specular,
            wet -> Materials.wet_road, shadows -> Shadows.enabled / darkness, dusk / hour -> Lighting.

    The ground truth of every factor sequence and strength is the base sequence's, bit for bit.

    Example:
        >>> scene = paper_sequence("S4T4", fog=0.02, exposure=0.5)
        >>> scene.factors.fog.density, scene.factors.light_change.exposure_per_frame
        (0.02, 0.5)
    """
    levels = FACTOR_SEQUENCES.get(name, {}) if isinstance(name, str) else {}
    base = name.split("+", 1)[0] if levels else name
    match = _NAME.match(base) if isinstance(base, str) else None
    if match is None:
        raise UserError(
            f"unknown paper sequence {name!r}; expected one of S1T1..S4T4, complex-S1T1..complex-S4T4 "
            f"or a factor sequence {sorted(FACTOR_SEQUENCES)}"
        )
    complex_, speed, texture = bool(match.group(1)), int(match.group(2)), int(match.group(3))
    camera = OnboardCamera(
        start=(0.0, -1.75, CAMERA_HEIGHT),
        speed=S1_SPEED * speed,
        yaw_amplitude_deg=PERTURBATION_DEG if complex_ else 0.0,
        pitch_amplitude_deg=PERTURBATION_DEG if complex_ else 0.0,
        period_s=PERTURBATION_PERIOD_FRAMES / FPS,
    )
    objects = [SceneObject("street", street(seed=seed), 0)]
    if complex_:
        car = vehicle()
        other_car = vehicle(paint=Material.PAINT_2)
        objects += [
            SceneObject(
                "oncoming",
                car,
                1,
                ConstantVelocity(start=(22.0, 1.75, 0.0), velocity=(-8.0, 0.0, 0.0), yaw_deg=180.0),
            ),
            SceneObject(
                "crossing",
                other_car,
                2,
                ConstantVelocity(start=(43.0, 8.0, 0.0), velocity=(0.0, -5.0, 0.0), yaw_deg=-90.0),
            ),
        ]
    strengths = {**levels, **strengths}
    meta = {"speed": speed, "texture": texture, "complex": complex_, "speed_mps": S1_SPEED * speed}
    if strengths:
        meta["factors"] = dict(strengths)
    scene = Scene(
        objects=tuple(objects),
        camera=CameraRig(paper_intrinsics(width=width, height=height), camera, baseline),
        num_frames=COMPLEX_FRAMES if complex_ else FRAMES[speed],
        fps=FPS,
        name=name,
        meta=meta,
        textures=default_textures(texture),
    )
    return apply_strengths(scene, strengths)
