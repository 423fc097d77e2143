"""The image-formation factors of a scene beyond the paper's world: motion blur, atmosphere, materials,
shadows, a change of light between frames, and the sensor.

Each factor is off by default and changes images only: flow, masks, depth, ids, disparity and scene flow
are the same to the bit with any factor on or off (the ground truth stays at the frame instants of an
ideal pinhole camera). A scene carries its factors (`Scene.factors`); `Scene.with_factors(fog=...)`
replaces some of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

from torchflow.arguments import check_seed
from torchflow.errors import UserError

__all__ = ["Factors", "Fog", "LightChange", "Materials", "MotionBlur", "Sensor", "Shadows"]


def _number(owner: str, name: str, value, low: float = 0.0, high: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
        span = f"[{low}, {high}]" if high < math.inf else f">= {low}"
        raise UserError(f"{owner}.{name} must be a finite number {span}, got {value!r}")
    if not math.isfinite(value):
        raise UserError(f"{owner}.{name} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class MotionBlur:
    """A shutter open for `shutter` of the frame period, centred on the frame instant (0: instantaneous).

    The image is the mean of N sub-frame renders at the midpoints of N equal parts of the open shutter
    (`sample_offsets`), N = ceil(D / `max_step_px`) within [1, `max_samples`] for a frame whose points
    move at most D pixels along their image paths while the shutter is open (`sample_count`; D is
    measured by `torchflow.render.motion_blur.shutter_displacement`), so consecutive samples lie within
    about `max_step_px` pixels of each other along every path. The ground truth stays at the frame
    instants.

    Attributes:
        shutter: the open time as a fraction of the frame period, in [0, 1] (0.5: film's 180° shutter).
        max_step_px: the largest image-space step between consecutive samples, pixels (> 0).
        max_samples: the cap on N (>= 1); a faster frame is sampled more coarsely than `max_step_px`.
    """

    shutter: float = 0.0
    max_step_px: float = 1.0
    max_samples: int = 32

    def __post_init__(self):
        _number("MotionBlur", "shutter", self.shutter, 0.0, 1.0)
        _number("MotionBlur", "max_step_px", self.max_step_px, 1e-3)
        if (
            isinstance(self.max_samples, bool)
            or not isinstance(self.max_samples, int)
            or self.max_samples < 1
        ):
            raise UserError(f"MotionBlur.max_samples must be an int >= 1, got {self.max_samples!r}")

    @property
    def on(self) -> bool:
        return self.shutter > 0

    def sample_count(self, displacement_px: float) -> int:
        """N for a frame whose points move up to `displacement_px` pixels (>= 0, +inf allowed) along their
        paths over the open shutter: ceil(displacement_px / max_step_px) within [1, max_samples]; 1 when
        the blur is off."""
        if (
            isinstance(displacement_px, bool)
            or not isinstance(displacement_px, (int, float))
            or not (displacement_px >= 0)
        ):
            raise UserError(f"displacement_px must be a number of pixels >= 0, got {displacement_px!r}")
        if not self.on:
            return 1
        if displacement_px == math.inf:
            return self.max_samples
        return min(self.max_samples, max(1, math.ceil(displacement_px / self.max_step_px)))

    def sample_offsets(self, count: int) -> tuple[float, ...]:
        """The times of `count` samples in frames from the frame instant: the midpoints
        shutter · ((i + 0.5) / count − 0.5), i = 0 .. count − 1, of `count` equal parts of the open
        shutter [−shutter / 2, shutter / 2] (exactly 0 for the middle sample of an odd count)."""
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise UserError(f"count must be an int >= 1, got {count!r}")
        return tuple(self.shutter * ((i + 0.5) / count - 0.5) for i in range(count))


@dataclass(frozen=True)
class Fog:
    """Koschmieder's law on the true distance d along each pixel's ray: colour = J e^(-βd) + A (1 - e^(-βd)),
    with extinction β = `density` per metre and airlight A; with `height_falloff` h > 0 the density decays
    as e^(-z / h) with height z above the road. The sky blends to the airlight."""

    density: float = 0.0
    airlight: tuple[float, float, float] = (0.78, 0.8, 0.82)
    height_falloff: float | None = None

    def __post_init__(self):
        _number("Fog", "density", self.density)
        rgb = tuple(_number("Fog", "airlight", c, 0.0, 1.0) for c in self.airlight)
        if len(rgb) != 3:
            raise UserError(f"Fog.airlight must be RGB, 3 numbers in [0, 1], got {self.airlight!r}")
        object.__setattr__(self, "airlight", rgb)
        if self.height_falloff is not None:
            _number("Fog", "height_falloff", self.height_falloff, 1e-6)

    @property
    def on(self) -> bool:
        return self.density > 0


@dataclass(frozen=True)
class Materials:
    """View-dependent reflection on chosen materials: a Blinn-Phong highlight over the Lambertian albedo
    (`torchflow.render.specular`), so that brightness constancy breaks where it breaks on real car
    paint, glass and wet roads.

    Attributes:
        specular: k_s, the strength of the highlight on car paint and glass (>= 0; 0: none).
        shininess: its exponent s (>= 1; higher: a tighter highlight), on every glossy material.
        wet_road: 0 dry .. 1 wet: the road's highlight (k_s = wet_road · `WET_SPECULAR`) and the darkening
            of its albedo (by wet_road · `WET_DARKENING`).
    """

    specular: float = 0.0
    shininess: float = 64.0
    wet_road: float = 0.0

    def __post_init__(self):
        _number("Materials", "specular", self.specular)
        _number("Materials", "shininess", self.shininess, 1.0)
        _number("Materials", "wet_road", self.wet_road, 0.0, 1.0)

    @property
    def on(self) -> bool:
        return self.specular > 0 or self.wet_road > 0


@dataclass(frozen=True)
class Shadows:
    """The sun's shadows of buildings and vehicles, by a shadow map rendered from the sun with torchflow's
    own rasteriser once a frame (`torchflow.render.shadows`); a shadowed point keeps the ambient light
    and `darkness` of the sun's term.

    Attributes:
        enabled: whether the sun casts shadows.
        resolution: texels along the longer side of the map (>= 16); the texel is the power of two in
            metres that fits the region the camera sees (0.25 m at 1024 for the paper's street).
        darkness: the share of the sun's light a shadowed point keeps, in [0, 1] (0: the sun's term is
            gone).
    """

    enabled: bool = False
    resolution: int = 1024
    darkness: float = 0.0

    def __post_init__(self):
        if type(self.enabled) is not bool:
            raise UserError(f"Shadows.enabled must be a bool, got {self.enabled!r}")
        if isinstance(self.resolution, bool) or not isinstance(self.resolution, int) or self.resolution < 16:
            raise UserError(f"Shadows.resolution must be an int >= 16, got {self.resolution!r}")
        _number("Shadows", "darkness", self.darkness, 0.0, 1.0)

    @property
    def on(self) -> bool:
        return self.enabled


@dataclass(frozen=True)
class LightChange:
    """A change of exposure between the frames: frame f's linear image is scaled by
    2^(exposure_per_frame · f) stops (0: constant)."""

    exposure_per_frame: float = 0.0

    def __post_init__(self):
        _number("LightChange", "exposure_per_frame", self.exposure_per_frame, -8.0, 8.0)

    @property
    def on(self) -> bool:
        return self.exposure_per_frame != 0


@dataclass(frozen=True)
class Sensor:
    """A camera sensor on the linear image x (`torchflow.render.sensor`; Foi et al., IEEE TIP 2008, and
    EMVA 1288): y = gain · (V x + n), n ~ N(0, `shot` · V x + `read`²) (shot noise growing with the
    signal, read noise of standard deviation `read`), V = 1 − `vignetting` · (1 − cos⁴ θ), then the tone
    curve clamp(y, 0, 1)^(1 / `gamma`) (1 keeps the values linear); the noise is seeded by (`seed`, frame,
    camera)."""

    shot: float = 0.0
    read: float = 0.0
    gain: float = 1.0
    vignetting: float = 0.0
    gamma: float = 1.0
    seed: int = 0

    def __post_init__(self):
        for name in ("shot", "read"):
            _number("Sensor", name, getattr(self, name))
        _number("Sensor", "gain", self.gain, 1e-6)
        _number("Sensor", "vignetting", self.vignetting, 0.0, 1.0)
        _number("Sensor", "gamma", self.gamma, 0.1, 10.0)
        check_seed(self.seed, "Sensor.seed")

    @property
    def on(self) -> bool:
        return self.shot > 0 or self.read > 0 or self.gain != 1 or self.vignetting > 0 or self.gamma != 1


@dataclass(frozen=True)
class Factors:
    """Every image-formation factor of a scene; the default changes nothing."""

    motion_blur: MotionBlur = field(default_factory=MotionBlur)
    fog: Fog = field(default_factory=Fog)
    materials: Materials = field(default_factory=Materials)
    shadows: Shadows = field(default_factory=Shadows)
    light_change: LightChange = field(default_factory=LightChange)
    sensor: Sensor = field(default_factory=Sensor)

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            kind = type(Factors.__dataclass_fields__[f.name].default_factory())
            if not isinstance(value, kind):
                raise UserError(f"Factors.{f.name} must be a {kind.__name__}, got {value!r}")

    @property
    def on(self) -> tuple[str, ...]:
        """The names of the factors that change the images."""
        return tuple(f.name for f in fields(self) if getattr(self, f.name).on)

    def replaced(self, **changes) -> Factors:
        """These factors with some replaced by name (e.g. fog=Fog(density=0.02))."""
        unknown = sorted(set(changes) - {f.name for f in fields(self)})
        if unknown:
            raise UserError(f"unknown factors {unknown}; choose from {[f.name for f in fields(self)]}")
        return replace(self, **changes)
