"""Tests of `torchflow.scene.textures`: road textures T1-T4 (contrast order, markings, determinism), the
other materials' textures, RMS contrast, sky colour, the default table and the texture sheet."""

from __future__ import annotations

import math

import pytest
import torch

from torchflow.scene import textures
from torchflow.scene.materials import Material
from torchflow.scene.texture_sheet import texture_sheet
from torchflow.scene.textures import (
    ROAD_CONTRASTS_SEED0,
    SKY_HORIZON,
    SKY_ZENITH,
    Texture,
    default_textures,
    facade_texture,
    foliage_texture,
    glass_texture,
    kerb_texture,
    paint_texture,
    rms_contrast,
    road_contrasts,
    road_texture,
    sidewalk_texture,
    sky_colour,
    tyre_texture,
)

REC709 = torch.tensor([0.2126, 0.7152, 0.0722])


def luminance(image: torch.Tensor) -> torch.Tensor:
    return (image * REC709[:, None, None]).sum(0)


def patch_luminance(texture: Texture, u_m: float, v_m: float, half: int = 2) -> float:
    """Mean luminance of the (2·half + 1)² texels around the texel holding uv = (u_m, v_m) metres."""
    _, h, w = texture.image.shape
    col = int(u_m / texture.metres[0] * w)
    row = int(v_m / texture.metres[1] * h)
    return float(luminance(texture.image)[row - half : row + half + 1, col - half : col + half + 1].mean())


def clear_caches() -> None:
    for fn in (
        textures._road,
        textures._road_layers,
        sidewalk_texture,
        kerb_texture,
        facade_texture,
        paint_texture,
        glass_texture,
    ):
        fn.cache_clear()


def check_texture(texture: Texture) -> None:
    image = texture.image
    assert isinstance(texture, Texture)
    assert image.dtype == torch.float32 and image.device.type == "cpu"
    assert image.dim() == 3 and image.shape[0] == 3
    for n in image.shape[1:]:
        assert n & (n - 1) == 0, f"texture size {tuple(image.shape)} is not a power of two"
    assert float(image.min()) >= 0.0 and float(image.max()) <= 1.0
    assert all(m > 0 for m in texture.metres) and len(texture.metres) == 2


class TestTexture:
    @pytest.mark.parametrize(
        ("image", "metres"),
        [
            (torch.zeros(4, 4), (1.0, 1.0)),
            (torch.zeros(1, 4, 4), (1.0, 1.0)),
            (torch.zeros(3, 0, 4), (1.0, 1.0)),
            (torch.zeros(3, 4, 4, dtype=torch.int64), (1.0, 1.0)),
            (torch.zeros(3, 4, 4), (0.0, 1.0)),
            (torch.zeros(3, 4, 4), (1.0,)),
        ],
    )
    def test_bad_input(self, image, metres):
        with pytest.raises(ValueError, match="Texture"):
            Texture(image, metres)


class TestRoadTexture:
    @pytest.mark.parametrize("level", [1, 2, 3, 4])
    def test_cardinality(self, level):
        texture = road_texture(level)
        check_texture(texture)
        assert texture.image.shape == (3, 1024, 1024)
        assert texture.metres == (12.0, 7.0)

    def test_contrast_strictly_increases(self):
        for markings in (True, False):
            c = road_contrasts(0, markings=markings)
            assert all(a < b for a, b in zip(c, c[1:], strict=False)), c
        c = road_contrasts(1)
        assert all(a < b for a, b in zip(c, c[1:], strict=False)), c

    def test_reported_contrasts(self):
        assert tuple(round(c, 3) for c in road_contrasts(0)) == ROAD_CONTRASTS_SEED0
        assert f"T1 {ROAD_CONTRASTS_SEED0[0]:.3f}" in textures.__doc__

    def test_reproducible_from_seed(self):
        first = [road_texture(level, 0).image for level in (1, 4)]
        clear_caches()
        second = [road_texture(level, 0).image for level in (1, 4)]
        for a, b in zip(first, second, strict=True):
            assert a is not b and torch.equal(a, b)
        other = road_texture(4, 1).image
        assert float((other - second[1]).abs().mean()) > 0.02

    @pytest.mark.parametrize("level", [1, 2, 3, 4])
    def test_markings_where_documented(self, level):
        road, bare = road_texture(level), road_texture(level, markings=False)
        painted = (road.image != bare.image).any(0)  # H×W, rows across the road, columns along it
        row, col = torch.arange(1024, dtype=torch.float64), torch.arange(1024, dtype=torch.float64)
        row_lo, row_hi = row * 7.0 / 1024, (row + 1) * 7.0 / 1024

        def rows_over(centre):
            return (row_hi > centre - 0.06) & (row_lo < centre + 0.06)

        dash = col * 12.0 / 1024 < 3.0  # the centre line is painted for uv[0] mod 12 in [0, 3)
        expected = (rows_over(0.15) | rows_over(6.85))[:, None] | (rows_over(3.5)[:, None] & dash[None, :])
        assert torch.equal(painted, expected)
        # The paint is white: bright on the centre line's dash and on both edge lines, dark in the gap.
        for u in (0.1, 1.5, 2.9):
            assert patch_luminance(road, u, 3.5) > 0.7
        for u in (0.5, 4.0, 8.0, 11.5):
            for v in textures.EDGE_LINES:
                assert patch_luminance(road, u, v) > 0.7
        asphalt = patch_luminance(road, 6.0, 1.75, half=20)
        assert asphalt < 0.45
        for u in (3.1, 7.5, 11.9):
            assert patch_luminance(road, u, 3.5) == pytest.approx(patch_luminance(bare, u, 3.5), abs=1e-6)

    def test_without_markings(self):
        bare = road_texture(1, markings=False)
        assert patch_luminance(bare, 1.5, 3.5) < 0.45
        assert patch_luminance(bare, 1.5, 0.15) < 0.45

    @pytest.mark.parametrize("level", [0, 5, -1, 2.0, "T1", True, None])
    def test_bad_level(self, level):
        with pytest.raises(ValueError, match="level"):
            road_texture(level)

    @pytest.mark.parametrize("seed", [-1, 1.5, True])
    def test_bad_seed(self, seed):
        with pytest.raises(ValueError, match="seed"):
            road_texture(1, seed)


class TestRmsContrast:
    def test_constant_image(self):
        assert rms_contrast(torch.full((3, 4, 4), 0.3)) == 0.0

    def test_two_level_grey(self):
        image = torch.full((3, 2, 8), 0.25)
        image[:, :, 4:] = 0.75
        assert rms_contrast(image) == pytest.approx(0.5, rel=1e-9)

    def test_rec709_weights(self):
        image = torch.zeros(3, 1, 2, dtype=torch.float64)
        image[0, 0, 0], image[1, 0, 1] = 1.0, 1.0  # a red and a green pixel
        mean, std = (0.2126 + 0.7152) / 2, (0.7152 - 0.2126) / 2
        assert rms_contrast(image) == pytest.approx(std / mean, rel=1e-12)

    @pytest.mark.parametrize("shape", [(4, 4), (1, 4, 4), (3, 0, 4), (2, 3, 4, 4)])
    def test_bad_shape(self, shape):
        with pytest.raises(ValueError, match="image"):
            rms_contrast(torch.ones(shape))

    def test_black_image(self):
        with pytest.raises(ValueError, match="mean luminance"):
            rms_contrast(torch.zeros(3, 2, 2))


class TestOtherTextures:
    def test_cardinality(self):
        for texture in (
            sidewalk_texture(0),
            kerb_texture(0),
            facade_texture(0, 3),
            paint_texture(0, 2),
            glass_texture(0),
            tyre_texture(),
        ):
            check_texture(texture)

    def test_reproducible_and_seeded(self):
        makers = [sidewalk_texture, kerb_texture, glass_texture, facade_texture, paint_texture]
        first = [make(0).image for make in makers]
        clear_caches()
        for make, a in zip(makers, first, strict=True):
            assert torch.equal(make(0).image, a)
            assert not torch.equal(make(1).image, a)

    def test_tiles_without_seams(self):
        """The step across the wrap-around (last texel to first) is no bigger than steps inside."""
        tiles = [road_texture(level, markings=False) for level in (1, 4)] + [
            sidewalk_texture(0),
            kerb_texture(0),
            glass_texture(0),
            paint_texture(0, 0),
            *[facade_texture(0, variant) for variant in range(4)],
        ]
        for texture in tiles:
            lum = luminance(texture.image)
            for dim in (0, 1):
                steps = (lum - lum.roll(1, dim)).abs().mean(1 - dim)  # steps[0] is the wrap
                assert float(steps[0]) <= float(steps[1:].max()) + 1e-6

    def test_sidewalk_joints(self):
        sidewalk = sidewalk_texture(0)
        # Joints every 0.5 m in both directions are darker than the slab centres.
        slabs = [
            patch_luminance(sidewalk, 0.25 + 0.5 * i, 0.25 + 0.5 * j) for i in range(8) for j in range(8)
        ]
        joints = [patch_luminance(sidewalk, 0.5 * i, 1.1, half=0) for i in range(1, 8)]
        assert max(joints) < min(slabs) - 0.1

    def test_facade_variants_differ(self):
        facades = [facade_texture(0, variant) for variant in range(8)]
        for i, a in enumerate(facades):
            for b in facades[i + 1 :]:
                assert a.image.shape != b.image.shape or not torch.equal(a.image, b.image)
        assert len({f.metres for f in facades}) > 1

    @pytest.mark.parametrize("variant", range(8))
    def test_facade_has_window_grid(self, variant):
        facade = facade_texture(0, variant)
        image, (_, height_m) = facade.image, facade.metres
        storey = height_m / 4

        def row_spread(z):  # colour spread across the texel row at height z (uv[1], metres)
            row = image[:, int(z / height_m * image.shape[1])]
            return float(row.std(1).max())

        for k in range(4):  # bare wall below each sill, windows 1.5 m above each floor
            assert row_spread(k * storey + 0.5) < 0.06
            assert row_spread(k * storey + 1.5) > 0.1

    def test_paint_variants_have_distinct_colours(self):
        means = {tuple(paint_texture(0, v).image.mean((1, 2)).mul(20).round().tolist()) for v in range(8)}
        assert len(means) == 8

    def test_glass_lighter_towards_the_top(self):
        lum = luminance(glass_texture(0).image)
        rows = lum.shape[0] // 2  # the first metre of uv[1], a car window's height
        assert float(lum[rows - 16 : rows].mean()) > float(lum[:16].mean()) + 0.02

    def test_tyre_is_constant(self):
        image = tyre_texture().image
        assert torch.equal(image, image[:, :1, :1].expand_as(image))

    def test_bad_variant(self):
        with pytest.raises(ValueError, match="variant"):
            facade_texture(0, -1)


class TestSkyColour:
    def test_horizon_and_zenith(self):
        colour = sky_colour(torch.tensor([-0.3, 0.0, math.pi / 2, 2.0]))
        assert colour.shape == (4, 3) and colour.dtype == torch.float32
        assert torch.allclose(colour[0], torch.tensor(SKY_HORIZON))
        assert torch.allclose(colour[1], torch.tensor(SKY_HORIZON))
        assert torch.allclose(colour[2], torch.tensor(SKY_ZENITH))
        assert torch.allclose(colour[3], torch.tensor(SKY_ZENITH))

    def test_monotone_towards_zenith(self):
        blue_share = sky_colour(torch.linspace(0.0, math.pi / 2, 32))
        red = blue_share[:, 0]
        assert bool((red[1:] < red[:-1]).all())
        assert sky_colour(0.1).shape == (3,)


class TestDefaultTextures:
    def test_one_texture_per_material(self):
        table = default_textures(3)
        assert set(table) == {int(m) for m in Material} - {int(Material.FOLIAGE)}
        assert all(type(k) is int for k in table)
        for texture in table.values():
            check_texture(texture)
        assert torch.equal(table[int(Material.ROAD)].image, road_texture(3).image)
        assert not torch.equal(default_textures(1)[int(Material.ROAD)].image, table[int(Material.ROAD)].image)

    def test_street_content_materials_only_where_used(self):
        from torchflow.scene.builders.furniture import tree
        from torchflow.scene.scene import SceneObject

        with_tree = default_textures(3, objects=[SceneObject("tree", tree(), 1)])
        assert set(with_tree) == {int(m) for m in Material}
        assert torch.equal(with_tree[int(Material.FOLIAGE)].image, foliage_texture().image)
        green = with_tree[int(Material.FOLIAGE)].image.mean((1, 2))
        assert green[1] > green[0] and green[1] > green[2]

    def test_bad_level(self):
        with pytest.raises(ValueError, match="level"):
            default_textures(7)


class TestTextureSheet:
    def test_cardinality(self):
        sheet = texture_sheet(0, cell=32)
        assert sheet.shape == (3, 3 * 32 + 32, 6 * 32 + 56)
        assert sheet.dtype == torch.float32
        assert float(sheet.min()) >= 0.0 and float(sheet.max()) <= 1.0
