"""Deterministic drawing primitives of the procedural textures (`torchflow.scene.textures`): seeded
generators, uniform and value noise, fractal sums, box-filtered bands and colour blends.

Every primitive uses `torch.rand` / `torch.randint` on the CPU and then only indexing and one-operation
elementwise kernels, each exact or correctly rounded in IEEE 754 (see the textures module's
"Determinism"), so the same arguments give the same bits on any machine with the same torch version.
"""

from __future__ import annotations

from numbers import Integral

import torch

from torchflow.errors import UserError

__all__ = [
    "SALT",
    "blend",
    "box_band",
    "draw_generator",
    "fbm",
    "pick_palette",
    "smooth_axis",
    "texel_centres",
    "tinted_grey",
    "uniform",
    "value_noise",
]

# Salts keep the streams of different texture kinds apart for the same seed.
SALT = {"road": 1, "sidewalk": 2, "kerb": 3, "facade": 4, "paint": 5, "glass": 6, "palette": 7, "foliage": 8}


def draw_generator(kind: str, seed: int, variant: int = 0) -> torch.Generator:
    for name, value in (("seed", seed), ("variant", variant)):
        if isinstance(value, bool) or not isinstance(value, Integral) or value < 0:
            raise UserError(f"{name} must be a non-negative int, got {value!r}")
    return torch.Generator().manual_seed((int(seed) * 1_000_003 + int(variant) * 1_009 + SALT[kind]) % 2**63)


def pick_palette(seed: int, variant: int, palette) -> int:
    """Index of a variant's colour: consecutive variants get different colours, the seed rotates them."""
    offset = int(torch.randint(0, len(palette), (1,), generator=draw_generator("palette", seed)))
    return (variant + offset) % len(palette)


def uniform(gen: torch.Generator, *shape: int) -> torch.Tensor:
    return torch.rand(shape, generator=gen, dtype=torch.float32)


def smooth_axis(lattice: torch.Tensor, n: int, dim: int, shift: int) -> torch.Tensor:
    """Periodic smoothstep interpolation of `lattice` along `dim` from its length to n samples, the
    result rolled by `shift` samples."""
    cells = lattice.shape[dim]
    step = n // cells
    i = torch.remainder(torch.arange(n) - shift, n)
    f = (i % step).to(torch.float32) / step
    s = f * f * (3.0 - 2.0 * f)
    a = lattice.index_select(dim, i // step)
    b = lattice.index_select(dim, (i // step + 1) % cells)
    s = s.view(-1, 1) if dim == 0 else s.view(1, -1)
    return a + (b - a) * s


def value_noise(gen: torch.Generator, size: tuple[int, int], cells: tuple[int, int]) -> torch.Tensor:
    """(H, W) periodic value noise in [0, 1), mean 1/2: uniform values on a cells[0] × cells[1] lattice,
    smoothstep-interpolated, shifted by a random sub-cell offset so octaves do not share a grid."""
    (h, w), (ch, cw) = size, cells
    if h % ch or w % cw:
        raise UserError(f"noise cells {cells} must divide the texture size {size}")
    lattice = uniform(gen, ch, cw)
    shift = torch.randint(0, max(h // ch, w // cw), (2,), generator=gen)
    # Interpolate the short axis of the small lattice first, then copy rows: cheap contiguous gathers.
    rows = smooth_axis(lattice, w, 1, int(shift[1]) % (w // cw))
    return smooth_axis(rows, h, 0, int(shift[0]) % (h // ch))


def fbm(gen: torch.Generator, size: tuple[int, int], octaves) -> torch.Tensor:
    """Zero-mean sum of value-noise octaves, each given as (cells_h, cells_w, amplitude)."""
    total = torch.zeros(size, dtype=torch.float32)
    for ch, cw, amplitude in octaves:
        total = total + (value_noise(gen, size, (ch, cw)) - 0.5) * amplitude
    return total


def texel_centres(n: int, metres: float) -> torch.Tensor:
    """Texel-centre coordinates in metres along an axis of n texels (float64)."""
    return (torch.arange(n, dtype=torch.float64) + 0.5) * (metres / n)


def box_band(
    x: torch.Tensor, texel: float, lo: float, hi: float, period: float | None = None
) -> torch.Tensor:
    """Fraction of each texel [x ± texel/2] inside [lo, hi] (a box-filtered, alias-free edge); with a
    period, of the band repeated every period (lo, hi within one period)."""
    if period is not None:
        x = x - torch.floor(x / period) * period
        return sum(box_band(x, texel, lo + k * period, hi + k * period) for k in (-1, 0, 1))
    inside = (x + texel / 2).clamp(max=hi) - (x - texel / 2).clamp(min=lo)
    return (inside.clamp(min=0.0) / texel).clamp(max=1.0)


def blend(base: torch.Tensor, colour, alpha: torch.Tensor) -> torch.Tensor:
    """Blend a (3, H, W) image towards an RGB colour (tuple or (3, H, W)) with weight alpha (H, W)."""
    colour = torch.as_tensor(colour, dtype=torch.float32)
    colour = colour.view(3, 1, 1) if colour.dim() == 1 else colour
    return base + (colour - base) * alpha.to(torch.float32)


def tinted_grey(value: torch.Tensor, tint) -> torch.Tensor:
    return value[None] * torch.tensor(tint, dtype=torch.float32).view(3, 1, 1)
