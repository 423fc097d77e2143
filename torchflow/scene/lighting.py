"""The light of a scene: a sun, an ambient term and a sky gradient."""

from __future__ import annotations

import math
from dataclasses import dataclass

from torchflow.errors import UserError

__all__ = ["Lighting"]


@dataclass(frozen=True)
class Lighting:
    """A sun and ambient light; the sky is a vertical gradient by ray elevation.

    Surfaces are shaded albedo × (ambient + sun · max(0, n · l)); the sky colour of a pixel blends from
    `sky_horizon` at elevation 0 (and below) to `sky_zenith` at 30° and above, linearly in elevation.

    Attributes:
        sun_direction: (3,) world direction towards the sun (normalised on use; not zero).
        sun: irradiance of the sun (fraction of albedo at normal incidence), >= 0.
        ambient: ambient term added everywhere, >= 0.
        sky_horizon, sky_zenith: RGB in [0, 1] of the sky at the horizon and at 30° elevation and above.
        colour: RGB >= 0, the colour of the light over the whole view (sun, ambient and the sky they
            light), applied to the rendered image (`torchflow.render.formation`); (1, 1, 1): none.
    """

    sun_direction: tuple[float, float, float] = (-0.5, 0.35, 0.8)
    sun: float = 0.65
    ambient: float = 0.35
    sky_horizon: tuple[float, float, float] = (0.78, 0.85, 0.93)
    sky_zenith: tuple[float, float, float] = (0.42, 0.6, 0.85)
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self):
        direction = _triple(self.sun_direction, "sun_direction")
        if not any(direction):
            raise UserError("Lighting.sun_direction must not be zero")
        object.__setattr__(self, "sun_direction", direction)
        for name in ("sun", "ambient"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
                raise UserError(f"Lighting.{name} must be a finite number >= 0, got {value!r}")
            if not math.isfinite(value):
                raise UserError(f"Lighting.{name} must be a finite number >= 0, got {value!r}")
        for name in ("sky_horizon", "sky_zenith"):
            rgb = _triple(getattr(self, name), name)
            if not all(0 <= c <= 1 for c in rgb):
                raise UserError(f"Lighting.{name} must be RGB in [0, 1], got {rgb}")
            object.__setattr__(self, name, rgb)
        colour = _triple(self.colour, "colour")
        if not all(c >= 0 for c in colour):
            raise UserError(f"Lighting.colour must be RGB >= 0, got {colour}")
        object.__setattr__(self, "colour", colour)


def _triple(value, name: str) -> tuple[float, float, float]:
    try:
        out = tuple(float(c) for c in value)
    except (TypeError, ValueError):
        raise UserError(f"Lighting.{name} must be 3 numbers, got {value!r}") from None
    if len(out) != 3 or not all(math.isfinite(c) for c in out):
        raise UserError(f"Lighting.{name} must be 3 finite numbers, got {value!r}")
    return out
