"""Procedural textures of the urban scenario, keyed by material id: the four road textures T1-T4 of the
paper (Onkarappa & Sappa: same geometry, increasing contrast) and paving, kerb, facades, car paint, glass,
tyres and the sky.

Texture lookup. Every mesh carries uv in metres along its surface (see `torchflow.scene.urban`). A
`Texture` covers `metres = (width_m, height_m)` of surface and tiles with wrap-around: texture
coordinate s = uv / metres (mod 1); column j of the image covers s[0] in [j, j + 1) / W and row i covers
s[1] in [i, i + 1) / H. Row 0 is at uv[1] = 0 (no flip), which is what `grid_sample` with
`align_corners=False` and grid = 2·s − 1 reads; on box sides uv[1] = 0 is the bottom edge, so facades
are stored upside down as images (`texture_sheet` flips them back for viewing).

Determinism. Textures are drawn on the CPU from a `torch.Generator` seeded by the arguments, with
`torch.rand` / `torch.randint` (serial Mersenne Twister) and then only indexing and one-operation
elementwise kernels: +, −, ×, ÷, floor, min, max, each exact or correctly rounded in IEEE 754, so neither
SIMD width, FMA contraction nor thread count can change a bit. No reductions, FFTs, `randn`, floating-point
`remainder` or transcendental functions. The same arguments give bit-identical textures on any machine
with the same torch version.

Road contrast (`rms_contrast` of the whole 12 m × 7 m tile, lane markings included, seed 0), see
`ROAD_CONTRASTS_SEED0`: T1 0.244, T2 0.259, T3 0.308, T4 0.389; asphalt alone (no markings):
T1 0.043, T2 0.106, T3 0.211, T4 0.332. The markings alone give the tile ~0.24, so the asphalt is what
changes between levels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral

import torch

from torchflow.caches import memoize
from torchflow.errors import UserError
from torchflow.scene.materials import FACADES, PAINTS, Material
from torchflow.scene.procedural import (
    blend,
    box_band,
    draw_generator,
    fbm,
    pick_palette,
    texel_centres,
    tinted_grey,
    uniform,
    value_noise,
)

__all__ = [
    "CENTRE_LINE",
    "EDGE_LINES",
    "LINE_WIDTH",
    "ROAD_CONTRASTS_SEED0",
    "ROAD_LEVELS",
    "ROAD_TILE_LENGTH",
    "ROAD_WIDTH",
    "SKY_HORIZON",
    "SKY_ZENITH",
    "WRAPS",
    "Texture",
    "default_textures",
    "facade_texture",
    "foliage_texture",
    "glass_texture",
    "kerb_texture",
    "paint_texture",
    "rms_contrast",
    "road_contrasts",
    "road_texture",
    "sidewalk_texture",
    "sky_colour",
    "tyre_texture",
]

ROAD_WIDTH = 7.0  # m, uv[1] across the road runs 0..7 from the right edge
ROAD_TILE_LENGTH = 12.0  # m: one 3 m dash and a 9 m gap of the centre line
DASH, GAP = 3.0, 9.0  # m, the centre line is painted where uv[0] mod 12 lies in [0, 3)
CENTRE_LINE = 3.5  # m, uv[1] of the dashed centre line's middle
EDGE_LINES = (0.15, 6.85)  # m, uv[1] of the solid edge lines' middles
LINE_WIDTH = 0.12  # m, width of every lane marking
ROAD_LEVELS = (1, 2, 3, 4)
ROAD_CONTRASTS_SEED0 = (0.244, 0.259, 0.308, 0.389)  # rms_contrast(road_texture(level, 0)), 3 decimals
SKY_ZENITH = (0.30, 0.48, 0.80)  # RGB straight up
SKY_HORIZON = (0.78, 0.85, 0.92)  # RGB at and below the horizon
WRAPS = ("repeat", "clamp", "mirror")  # how a Texture continues outside its tile

# Zero-mean noise gain of the asphalt per level; the pattern is the same, only its amplitude grows.
_ROAD_GAIN = {1: 0.1, 2: 0.25, 3: 0.5, 4: 0.8}
_ASPHALT = 0.34
_PAINT_WHITE = (0.86, 0.86, 0.83)


@dataclass(frozen=True)
class Texture:
    """One tiling texture. Textures are cached and shared: clone `image` before changing it in place.

    Attributes:
        image: (3, H, W) float32 RGB in [0, 1] on the CPU; columns along uv[0], rows along uv[1].
        metres: (width_m, height_m), the surface one tile covers along uv[0] and uv[1]; texture
            coordinate = uv / metres, wrapped into [0, 1).
        wrap: how the tile continues outside [0, 1) along uv[0] and uv[1], each one of `WRAPS`: "repeat"
            (the default: it tiles), "clamp" (its edge texels extend) or "mirror" (it repeats mirrored).
    """

    image: torch.Tensor
    metres: tuple[float, float]
    wrap: tuple[str, str] = ("repeat", "repeat")

    def __post_init__(self):
        image = self.image
        if not (isinstance(image, torch.Tensor) and image.is_floating_point() and image.dim() == 3):
            raise UserError(
                f"Texture.image must be a float (3, H, W) tensor, got {getattr(image, 'shape', image)!r}"
            )
        if image.shape[0] != 3 or image.shape[1] == 0 or image.shape[2] == 0:
            raise UserError(
                f"Texture.image must have shape (3, H, W) with H, W > 0, got {tuple(image.shape)}"
            )
        if len(self.metres) != 2 or not all(0 < m < math.inf for m in self.metres):
            raise UserError(f"Texture.metres must be two positive lengths, got {self.metres!r}")
        if len(self.wrap) != 2 or any(w not in WRAPS for w in self.wrap):
            raise UserError(f"Texture.wrap must be two of {WRAPS} (along u, along v), got {self.wrap!r}")


def rms_contrast(image: torch.Tensor) -> float:
    """RMS contrast of an RGB image: standard deviation of its luminance divided by the mean luminance.

    Luminance Y = 0.2126 R + 0.7152 G + 0.0722 B (Rec. 709 weights, on the stored values); the standard
    deviation is the population one (divide by the pixel count). This is the usual normalised RMS contrast
    of complex images (Peli, "Contrast in complex images", JOSA A 7(10), 1990, reviews it; Peli's own
    form omits the division by the mean for intensities normalised to [0, 1]).

    Args:
        image: (3, H, W) RGB, any float dtype.
    """
    if image.dim() != 3 or image.shape[0] != 3 or image.numel() == 0:
        raise UserError(f"image must have shape (3, H, W) with H, W > 0, got {tuple(image.shape)}")
    weights = torch.tensor([0.2126, 0.7152, 0.0722], dtype=torch.float64, device=image.device)
    luminance = (image.to(torch.float64) * weights[:, None, None]).sum(0)
    mean = luminance.mean()
    if not mean > 0:
        raise UserError("image has zero mean luminance; its RMS contrast is undefined")
    return float(luminance.std(correction=0) / mean)


def _finish(image: torch.Tensor, metres: tuple[float, float]) -> Texture:
    return Texture(image.clamp(0.0, 1.0).contiguous(), (float(metres[0]), float(metres[1])))


def _check_level(level) -> int:
    if isinstance(level, bool) or not isinstance(level, Integral) or level not in ROAD_LEVELS:
        raise UserError(f"road texture level must be one of 1, 2, 3, 4 (T1-T4), got {level!r}")
    return int(level)


def road_texture(level: int, seed: int = 0, *, markings: bool = True) -> Texture:
    """Road texture T`level`: asphalt whose RMS contrast grows with the level, lane markings baked in.

    The asphalt is the same multi-scale pattern at every level, scaled by a level gain: patches of ~3 m,
    mottling at ~0.8 m, 20 cm and 10 cm, aggregate at ~5 cm and soft light stones / dark pores of 2-3 cm
    (smooth value noise, nothing finer than 4 texels), so a flow method finds structure at every distance
    (a pixel covers ~1.5 cm of road near the camera, ~10 cm at 10 m, ~40 cm at 20 m) while nothing sits at
    the texel scale to alias; the renderer's mipmaps average what is finer than a pixel. The
    markings (white, lightly worn, 0.12 m wide) are a dashed centre line at uv[1] = 3.5 m, painted where
    uv[0] mod 12 m lies in [0, 3) m, and solid edge lines at uv[1] = 0.15 m and 6.85 m.

    Args:
        level: 1..4 for T1 (smoothest) .. T4 (strongest contrast).
        seed: picks the noise; the same seed gives bit-identical textures.
        markings: bake the lane markings in (False gives bare asphalt, e.g. for a cross road).

    Returns:
        A 1024 × 1024 texture covering 12 m along the road × 7 m across it (1.2 cm × 0.7 cm texels).
    """
    return _road(_check_level(level), seed, bool(markings))


@memoize(maxsize=8, typed=True)
def _road(level: int, seed: int, markings: bool) -> Texture:
    relief, tint, paint = _road_layers(seed)
    value = _ASPHALT + relief * _ROAD_GAIN[level]
    image = torch.stack((value * tint, value, value * (2.0 - tint) * 1.02))
    if markings:
        image = blend(image, _PAINT_WHITE, paint)
    return _finish(image, (ROAD_TILE_LENGTH, ROAD_WIDTH))


@memoize(maxsize=2, typed=True)
def _road_layers(seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """What T1-T4 share, (H, W) each: zero-mean asphalt relief, red/blue tint, lane-marking paint cover."""
    size = (1024, 1024)  # rows across the road, columns along it
    gen = draw_generator("road", seed)
    grain = fbm(gen, size, [(2, 4, 0.12), (8, 16, 0.16), (32, 64, 0.2), (64, 128, 0.22), (128, 256, 0.3)])
    stones = (value_noise(gen, size, (128, 256)) - 0.75).clamp(min=0.0)
    pores = (0.25 - value_noise(gen, size, (128, 256))).clamp(min=0.0)
    relief = grain + (stones - pores) * 2.0
    tint = 1.0 + (value_noise(gen, size, (4, 8)) - 0.5) * 0.06
    across, along = texel_centres(size[0], ROAD_WIDTH), texel_centres(size[1], ROAD_TILE_LENGTH)
    dy, dx = ROAD_WIDTH / size[0], ROAD_TILE_LENGTH / size[1]
    half = LINE_WIDTH / 2
    dash = box_band(along, dx, 0.0, DASH, period=ROAD_TILE_LENGTH).to(torch.float32)
    centre = box_band(across, dy, CENTRE_LINE - half, CENTRE_LINE + half).to(torch.float32)
    edges = sum(box_band(across, dy, edge - half, edge + half) for edge in EDGE_LINES).to(torch.float32)
    cover = centre[:, None] * dash[None, :] + edges[:, None]
    wear = (0.5 + (value_noise(gen, size, (64, 128)) - 0.5) * 0.6).clamp(0.0, 1.0)
    return relief, tint, cover * (0.75 + wear * 0.25)


def road_contrasts(seed: int = 0, *, markings: bool = True) -> list[float]:
    """RMS contrast of T1..T4 for a seed (strictly increasing); seed 0 is `ROAD_CONTRASTS_SEED0`."""
    return [rms_contrast(road_texture(level, seed, markings=markings).image) for level in ROAD_LEVELS]


@memoize(maxsize=8, typed=True)
def sidewalk_texture(seed: int = 0) -> Texture:
    """Concrete paving slabs of 0.5 m × 0.5 m with 1.2 cm dark joints, each slab of its own shade, with
    stains and grain; 512 × 512 texels over 4 m × 4 m (7.8 mm texels)."""
    size, metres, slab = (512, 512), 4.0, 0.5
    gen = draw_generator("sidewalk", seed)
    n = int(metres / slab)
    shade = (uniform(gen, n, n) - 0.5) * 0.08
    shade = shade.repeat_interleave(size[0] // n, 0).repeat_interleave(size[1] // n, 1)
    value = 0.62 + shade + fbm(gen, size, [(4, 4, 0.12), (32, 32, 0.08), (128, 128, 0.1)])
    image = tinted_grey(value, (1.0, 0.97, 0.91))
    x, texel = texel_centres(size[1], metres), metres / size[1]
    joint = box_band(x, texel, -0.006, 0.006, period=slab)
    joints = 1.0 - (1.0 - joint[None, :]) * (1.0 - joint[:, None])
    return _finish(blend(image, (0.30, 0.29, 0.27), joints * 0.9), (metres, metres))


@memoize(maxsize=8, typed=True)
def kerb_texture(seed: int = 0) -> Texture:
    """Speckled grey granite kerbstones 1 m long with mortar joints; 512 × 64 texels over 2 m × 0.25 m.

    Statistically the same at every height, so it reads the same whichever way a kerb's uv[1] runs.
    """
    size, metres = (64, 512), (2.0, 0.25)
    gen = draw_generator("kerb", seed)
    stone = torch.tensor([0.0, 0.05])[torch.arange(size[1]) // 256][None, :]  # two kerbstones per tile
    value = 0.55 + stone + fbm(gen, size, [(1, 8, 0.1), (8, 64, 0.2), (16, 128, 0.3)])
    flecks = (value_noise(gen, size, (16, 128)) - 0.75).clamp(min=0.0) * 1.6
    value = value + flecks - (0.25 - value_noise(gen, size, (16, 128))).clamp(min=0.0) * 1.6
    x, texel = texel_centres(size[1], metres[0]), metres[0] / size[1]
    joint = box_band(x, texel, -0.005, 0.005, period=1.0)
    image = blend(tinted_grey(value, (1.0, 1.0, 1.02)), (0.32, 0.32, 0.32), joint[None, :].expand(size))
    return _finish(image, metres)


_WALLS = (  # plaster and brick colours of the facades
    (0.86, 0.80, 0.66),
    (0.78, 0.62, 0.42),
    (0.62, 0.33, 0.24),
    (0.70, 0.70, 0.68),
    (0.90, 0.89, 0.85),
    (0.66, 0.74, 0.78),
    (0.84, 0.62, 0.52),
    (0.47, 0.26, 0.20),
)
_WINDOWS = (  # glass reflecting sky, dark glass, lit rooms, curtains
    (0.45, 0.56, 0.66),
    (0.16, 0.19, 0.23),
    (0.10, 0.12, 0.14),
    (0.88, 0.76, 0.45),
    (0.70, 0.25, 0.22),
    (0.82, 0.78, 0.68),
    (0.30, 0.45, 0.32),
    (0.28, 0.33, 0.45),
)


@memoize(maxsize=32, typed=True)
def facade_texture(seed: int = 0, variant: int = 0) -> Texture:
    """A building facade: a 4 × 4 grid of framed windows with sills in a plaster or brick wall.

    Each variant draws its own wall colour, bay width (2.25-3.25 m, whole 0.25 m bricks), storey height
    (2.7-3.6 m, whole 0.15 m brick courses), window proportions, frame colour and the colour of every
    window (sky reflection, dark glass, lit room or curtains), so buildings given different variants look
    different. Row 0 is the ground (uv[1] = 0).

    Returns:
        512 × 512 texels covering four bays × four storeys (texels of 1.8-2.5 cm × 2.1-2.8 cm).
    """
    gen = draw_generator("facade", seed, variant)
    size = (512, 512)
    params = uniform(gen, 10)
    # Whole bricks per bay and courses per storey, so the brick bond tiles without a seam.
    bay = round((2.2 + float(params[0])) / 0.25) * 0.25
    storey = round((2.8 + 0.8 * float(params[1])) / 0.15) * 0.15
    win_w, win_h = bay * (0.4 + 0.25 * float(params[2])), storey * (0.42 + 0.18 * float(params[3]))
    sill_z = 0.85 + 0.15 * float(params[4])
    wall = _WALLS[pick_palette(seed, variant, _WALLS)]
    wall_colour = tuple(c * (0.92 + 0.16 * float(params[5])) for c in wall)
    brick = bool(params[6] < 0.35)
    metres = (4 * bay, 4 * storey)
    x, z = texel_centres(size[1], metres[0]), texel_centres(size[0], metres[1])
    dx, dz = metres[0] / size[1], metres[1] / size[0]

    value = 1.0 + fbm(gen, size, [(2, 2, 0.12), (16, 16, 0.06), (128, 128, 0.08)])
    if brick:  # 25 × 7.5 cm courses in running bond with 1 cm mortar
        course = torch.floor(z / 0.075)
        offset = (course - torch.floor(course / 2.0) * 2.0)[:, None] * 0.125
        mortar = 1.0 - (1.0 - box_band(z, dz, -0.005, 0.005, period=0.075)[:, None]) * (
            1.0 - box_band(x[None, :] + offset, dx, -0.005, 0.005, period=0.25)
        )
        value = value * (1.0 - mortar.to(torch.float32) * 0.3)
    image = tinted_grey(value, wall_colour)
    if params[8] < 0.5:  # a string course at every floor
        course_colour = tuple(c * (0.75 + 0.4 * float(params[9])) for c in wall_colour)
        image = blend(image, course_colour, box_band(z, dz, 0.0, 0.18, period=storey)[:, None].expand(size))

    def rect(x0, x1, z0, z1):
        return box_band(z, dz, z0, z1, period=storey)[:, None] * box_band(x, dx, x0, x1, period=bay)[None, :]

    x0, z0 = (bay - win_w) / 2, sill_z
    frame = 0.06
    image = blend(image, (0.82, 0.81, 0.78), rect(x0 - 0.08, x0 + win_w + 0.08, z0 - 0.07, z0))  # sills
    frame_colour = (0.92, 0.91, 0.88) if params[7] < 0.6 else (0.25, 0.18, 0.12)
    image = blend(image, frame_colour, rect(x0, x0 + win_w, z0, z0 + win_h))
    pane = rect(x0 + frame, x0 + win_w - frame, z0 + frame, z0 + win_h - frame)
    window_id = torch.floor(z / storey).long()[:, None] * 4 + torch.floor(x / bay).long()[None, :]
    choice = (uniform(gen, 16) * len(_WINDOWS)).long()
    colours = torch.tensor(_WINDOWS, dtype=torch.float32)[choice]  # 16×3, one colour per window
    above_sill = z - z0
    height_in_pane = (above_sill - torch.floor(above_sill / storey) * storey)[:, None].to(
        torch.float32
    ) / win_h
    glass = colours.T[:, window_id] * (0.8 + 0.3 * height_in_pane.clamp(0.0, 1.0))  # lighter upwards
    image = blend(image, glass, pane)
    mullion = box_band(x, dx, bay / 2 - 0.025, bay / 2 + 0.025, period=bay)[None, :]
    image = blend(image, frame_colour, pane * mullion)
    return _finish(image, metres)


_PAINTS = (
    (0.62, 0.07, 0.06),
    (0.08, 0.18, 0.45),
    (0.72, 0.73, 0.74),
    (0.92, 0.92, 0.90),
    (0.06, 0.06, 0.07),
    (0.10, 0.33, 0.18),
    (0.85, 0.62, 0.08),
    (0.35, 0.36, 0.38),
)


@memoize(maxsize=16, typed=True)
def paint_texture(seed: int = 0, variant: int = 0) -> Texture:
    """Car paint: a solid colour (by variant) with soft horizontal reflection streaks, road dirt and
    metallic flake; 256 × 128 texels over 2 m × 1 m."""
    gen = draw_generator("paint", seed, variant)
    size = (128, 256)
    colour = _PAINTS[pick_palette(seed, variant, _PAINTS)]
    value = 1.0 + fbm(gen, size, [(8, 1, 0.35), (2, 4, 0.2), (32, 64, 0.12), (64, 128, 0.08)])
    image = tinted_grey(value, colour) + (value_noise(gen, size, (2, 4)) - 0.5)[None] * 0.08
    return _finish(image, (2.0, 1.0))


@memoize(maxsize=8, typed=True)
def foliage_texture(seed: int = 0) -> Texture:
    """Leaves: mid green with darker gaps and lighter sunlit clumps at a few scales (the canopies of
    `torchflow.scene.builders.furniture.tree`); 256 × 256 texels over 2 m × 2 m."""
    gen = draw_generator("foliage", seed)
    size = (256, 256)
    value = 1.0 + fbm(gen, size, [(4, 4, 0.25), (16, 16, 0.3), (64, 64, 0.2)])
    return _finish(tinted_grey(value, (0.16, 0.30, 0.10)), (2.0, 2.0))


@memoize(maxsize=8, typed=True)
def glass_texture(seed: int = 0) -> Texture:
    """Tinted car glass: dark blue-grey, lighter towards the top (sky reflection) over the first metre
    of uv[1] and darker again over the second (so the tile wraps without a step), with diagonal
    reflection bands; 128 × 256 texels over 1 m × 2 m."""
    gen = draw_generator("glass", seed)
    size, metres = (256, 128), (1.0, 2.0)
    x, z = texel_centres(size[1], metres[0]), texel_centres(size[0], metres[1])
    diagonal = x[None, :] + z[:, None]
    diagonal = diagonal - torch.floor(diagonal)  # periodic in both axes
    band = (1.0 - (diagonal - 0.35).abs() * 6.0).clamp(min=0.0) + (
        1.0 - (diagonal - 0.62).abs() * 12.0
    ).clamp(min=0.0) * 0.6
    sky = 1.0 - (z - 1.0).abs()
    value = (0.8 + 0.35 * sky[:, None] + 0.25 * band).to(torch.float32) + fbm(gen, size, [(8, 4, 0.1)])
    return _finish(tinted_grey(value, (0.16, 0.2, 0.25)), metres)


@memoize(maxsize=1, typed=True)
def tyre_texture() -> Texture:
    """Tyre rubber, one constant colour: the wheels (`primitives.prism`) carry no uv, so any pattern
    would be sampled at uv = 0 anyway. 4 × 4 texels over 1 m × 1 m."""
    return Texture(torch.tensor([0.06, 0.06, 0.065]).view(3, 1, 1).expand(3, 4, 4).contiguous(), (1.0, 1.0))


def sky_colour(elevation: torch.Tensor | float) -> torch.Tensor:
    """Sky colour of view rays by elevation: `SKY_HORIZON` at and below the horizon, blending to
    `SKY_ZENITH` straight up (weight sin(elevation) ** 0.6). The sky is untextured: it has no flow.

    Args:
        elevation: (...) angle of the ray above the horizontal plane, radians.

    Returns:
        (..., 3) float32 RGB in [0, 1].
    """
    elevation = torch.as_tensor(elevation, dtype=torch.float32)
    weight = torch.sin(elevation.clamp(0.0, math.pi / 2)).pow(0.6)[..., None]
    horizon = torch.tensor(SKY_HORIZON, dtype=torch.float32, device=elevation.device)
    zenith = torch.tensor(SKY_ZENITH, dtype=torch.float32, device=elevation.device)
    return horizon + (zenith - horizon) * weight


def default_textures(road_level: int, seed: int = 0, objects=(), materials=()) -> dict[int, Texture]:
    """One texture per material id (`Material`) of the paper's street for image formation, road texture
    T`road_level`; the k-th of `FACADES` and `PAINTS` gets facade and paint variant k. The materials of
    the street content beyond it (`Material.FOLIAGE`) get theirs only where `objects` (`SceneObject`s)
    use them, or where `materials` names them (a preset that may place them gives every scene the same
    set, so its scenes share a few atlases): a texture atlas packs every texture it is given, so a scene
    without them keeps the atlas, and the images, it has without them."""
    textures = {
        int(Material.ROAD): road_texture(road_level, seed),
        int(Material.SIDEWALK): sidewalk_texture(seed),
        int(Material.KERB): kerb_texture(seed),
        int(Material.FACADE): facade_texture(seed, 0),
        int(Material.PAINT): paint_texture(seed, 0),
        int(Material.GLASS): glass_texture(seed),
        int(Material.TYRE): tyre_texture(),
        int(Material.ROAD_PLAIN): road_texture(road_level, seed, markings=False),
        **{int(m): facade_texture(seed, k) for k, m in enumerate(FACADES) if k > 0},
        **{int(m): paint_texture(seed, k) for k, m in enumerate(PAINTS) if k > 0},
    }
    used = {int(m) for o in objects for m in torch.unique(o.mesh.face_material).tolist()}
    used |= {int(m) for m in materials}
    if int(Material.FOLIAGE) in used:
        textures[int(Material.FOLIAGE)] = foliage_texture(seed)
    return textures
