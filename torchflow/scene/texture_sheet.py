"""`texture_sheet`: every procedural texture of the street side by side, for a person to look at."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from torchflow.scene.materials import Material
from torchflow.scene.textures import (
    ROAD_LEVELS,
    Texture,
    default_textures,
    facade_texture,
    paint_texture,
    road_texture,
    sky_colour,
    tyre_texture,
)

__all__ = ["texture_sheet"]


def _panel(texture: Texture, cell: int) -> torch.Tensor:
    """The texture flipped so that uv[1] points up, resized to fit a cell × cell square at its aspect."""
    width_m, height_m = texture.metres
    scale = cell / max(width_m, height_m)
    w, h = max(1, round(width_m * scale)), max(1, round(height_m * scale))
    image = F.interpolate(texture.image.flip(1)[None], size=(h, w), mode="area")[0]
    panel = torch.full((3, cell, cell), 0.5)
    panel[:, cell - h :, :w] = image
    return panel


def texture_sheet(seed: int = 0, cell: int = 384) -> torch.Tensor:
    """All textures side by side for a person to look at: (3, 3·cell + 32, 6·cell + 56) float32 in [0, 1].

    Row 1: road T1-T4, sidewalk, kerb; row 2: facade variants 0-5; row 3: paint variants 0-2,
    glass, tyre and the sky gradient (horizon at the bottom). uv[1] points up in every panel.
    """
    textures = default_textures(1, seed)
    sky = sky_colour(torch.linspace(math.pi / 2, 0.0, cell)).T[:, :, None].expand(3, cell, cell)
    rows = [
        [_panel(road_texture(level, seed), cell) for level in ROAD_LEVELS]
        + [_panel(textures[int(Material.SIDEWALK)], cell), _panel(textures[int(Material.KERB)], cell)],
        [_panel(facade_texture(seed, variant), cell) for variant in range(6)],
        [_panel(paint_texture(seed, variant), cell) for variant in range(3)]
        + [_panel(textures[int(Material.GLASS)], cell), _panel(tyre_texture(), cell), sky],
    ]
    gutter = torch.full((3, cell, 8), 1.0)
    lines = [torch.cat([gutter] + [p for panel in row for p in (panel, gutter)], 2) for row in rows]
    spacer = torch.full((3, 8, lines[0].shape[2]), 1.0)
    return torch.cat([spacer] + [p for line in lines for p in (line, spacer)], 1)
