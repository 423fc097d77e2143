"""Image formation: mipmapped texture sampling, anti-aliasing, images of the paper pairs, gradients."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch
import torch.nn.functional as F

from torchflow.evaluation.validate import backward_warp, nrmse
from torchflow.raster import rasterize
from torchflow.render import (
    DEFAULT_FILTER_SIGMA,
    MipTexture,
    TextureAtlas,
    gaussian_filter,
    mip_textures,
    render_image,
    shade,
    sky_image,
    texture_atlas,
    texturing,
)
from torchflow.render import image as image_module
from torchflow.scene import transforms
from torchflow.scene.lighting import Lighting
from torchflow.scene.materials import Material
from torchflow.scene.presets import PAPER_NRMSE, paper_intrinsics, paper_sequence
from torchflow.scene.primitives import grid
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.textures import default_textures
from torchflow.scene.trajectory import OnboardCamera, Static
from torchflow.truth import render_pair
from torchflow.view import FrameView


def reference_sample(texture: MipTexture, uv: torch.Tensor, level: torch.Tensor) -> torch.Tensor:
    """A slow reference sampler, the oracle: a loop over mip levels, each a grid_sample of its points."""
    s = uv[:, 0] / texture.metres[0]
    t = uv[:, 1] / texture.metres[1]
    s, t = s - torch.floor(s), t - torch.floor(t)
    level = level.clamp(0, len(texture.levels) - 1)
    low = level.floor().long()
    frac = (level - low)[:, None]

    def bilinear(lv, s, t):
        padded = texture.levels[lv]
        h, w = padded.shape[2] - 2, padded.shape[3] - 2
        gx = (s * w + 0.5) / (w + 1) * 2 - 1  # texel centres at (i + 0.5) / w, align_corners=True
        gy = (t * h + 0.5) / (h + 1) * 2 - 1
        grid_ = torch.stack((gx, gy), -1).to(torch.float32)[None, None]
        return F.grid_sample(padded, grid_, mode="bilinear", padding_mode="border", align_corners=True)[
            0, :, 0
        ].T

    out = torch.zeros(uv.shape[0], 3)
    for lv in torch.unique(low).tolist():
        sel = (low == lv).nonzero().view(-1)
        a = bilinear(lv, s[sel], t[sel])
        if lv + 1 < len(texture.levels):
            a = a + (bilinear(lv + 1, s[sel], t[sel]) - a) * frac[sel]
        out[sel] = a
    return out


def reference_sample_planar(atlas_textures: dict):
    """A stand-in for `TextureAtlas.sample_planar` that samples every slot with `reference_sample`."""
    mips = [atlas_textures[m] for m in sorted(atlas_textures)]

    def sample_planar(self, slots, u, v, level, out=None):  # returns fresh samples, whatever `out`
        out = torch.zeros(u.shape[0], 3)
        for slot in torch.unique(slots).tolist():
            sel = (slots == slot).nonzero().view(-1)
            out[sel] = reference_sample(mips[slot], torch.stack((u[sel], v[sel]), 1), level[sel])
        return out.T

    return sample_planar


class TestMipTexture:
    def test_pyramid_reaches_one_texel(self):
        texture = MipTexture(torch.rand(3, 16, 64), (2.0, 1.0))
        sizes = [tuple(level.shape[2:]) for level in texture.levels]
        assert sizes[0] == (18, 66) and sizes[-1] == (3, 3)
        assert len(sizes) == 7  # 64 -> 1 along the longer side

    def test_level_zero_at_texel_centres_returns_texels(self):
        image = torch.rand(3, 8, 8)
        texture = MipTexture(image, (1.0, 1.0))
        i, j = torch.meshgrid(torch.arange(8), torch.arange(8), indexing="ij")
        uv = torch.stack(((j.flatten() + 0.5) / 8, (i.flatten() + 0.5) / 8), 1)
        samples = texture.sample(uv, torch.zeros(64))
        torch.testing.assert_close(samples, image.flatten(1).T, rtol=0, atol=1e-6)

    def test_wraps_around_seamlessly(self):
        texture = MipTexture(torch.rand(3, 8, 8), (2.0, 3.0))
        uv = torch.rand(50, 2) * torch.tensor([2.0, 3.0])
        level = torch.rand(50) * 3
        shifted = uv + torch.tensor([2.0 * 3, -3.0 * 2])
        torch.testing.assert_close(
            texture.sample(uv, level), texture.sample(shifted, level), rtol=0, atol=1e-5
        )
        # across the seam the bilinear sample blends the first and the last texel
        edge = texture.sample(torch.tensor([[0.0, 1.5 * 3.0 / 8]]), torch.zeros(1))
        row = texture.levels[0][0, :, 2, 1:-1]
        torch.testing.assert_close(edge[0], (row[:, 0] + row[:, -1]) / 2, rtol=0, atol=1e-6)

    def test_constant_texture_at_any_level(self):
        texture = MipTexture(torch.full((3, 32, 32), 0.25), (1.0, 1.0))
        samples = texture.sample(torch.rand(20, 2) * 5, torch.rand(20) * 8)
        torch.testing.assert_close(samples, torch.full((20, 3), 0.25))

    def test_bad_image(self):
        with pytest.raises(ValueError, match="texture"):
            MipTexture(torch.rand(4, 8, 8), (1.0, 1.0))

    def test_matches_the_reference_sampler(self):
        texture = MipTexture(torch.rand(3, 16, 24), (1.5, 0.75))
        uv = (torch.rand(500, 2) - 0.5) * 20
        level = torch.rand(500) * 7 - 1  # below 0 and above the top level too
        torch.testing.assert_close(
            texture.sample(uv, level), reference_sample(texture, uv, level), rtol=0, atol=1e-5
        )


class TestTextureAtlas:
    _gen = torch.Generator().manual_seed(1)
    TEXTURES = {
        0: MipTexture(torch.rand(3, 32, 64, generator=_gen), (12.0, 7.0)),
        3: MipTexture(torch.rand(3, 8, 8, generator=_gen), (1.0, 1.0)),
        5: MipTexture(torch.rand(3, 4, 16, generator=_gen), (2.0, 0.25)),
        7: MipTexture(torch.rand(3, 1, 1, generator=_gen), (1.0, 1.0)),
    }

    def test_every_material_and_level_matches_the_reference(self):
        atlas = TextureAtlas.build(self.TEXTURES)
        materials = torch.tensor(list(self.TEXTURES)).repeat_interleave(300)
        uv = (torch.rand(materials.shape[0], 2) - 0.3) * 30
        level = torch.rand(materials.shape[0]) * 8
        out = atlas.sample(atlas.slots_of(materials), uv, level)
        for m, texture in self.TEXTURES.items():
            sel = materials == m
            torch.testing.assert_close(
                out[sel], reference_sample(texture, uv[sel], level[sel]), rtol=0, atol=1e-5
            )

    def test_one_image_with_each_level_in_it(self):
        atlas = TextureAtlas.build(self.TEXTURES)
        assert atlas.texels.dim() == 3 and atlas.texels.shape[0] == 3 and atlas.max_levels == 7
        rects = atlas.level_rect.tolist()
        used = [r for r in rects if r[2] > 0]
        assert len(used) == sum(len(t.levels) for t in self.TEXTURES.values())
        # the padded rectangles lie inside the image and do not overlap
        height, width = atlas.texels.shape[1:]
        cover = torch.zeros(height, width, dtype=torch.int64)
        for x, y, w, h in used:
            assert x + w <= width and y + h <= height
            cover[y : y + h, x : x + w] += 1
        assert int(cover.max()) == 1
        slot, lv = 2, 1  # material 5, level 1: (2, 8) texels, stored padded
        x, y, w, h = rects[slot * atlas.max_levels + lv]
        padded = self.TEXTURES[5].levels[lv][0]
        assert atlas.level_size[:, slot * atlas.max_levels + lv].tolist() == [8.0, 2.0] and (w, h) == (10, 4)
        assert torch.equal(atlas.texels[:, y : y + h, x : x + w], padded)
        # the texture's levels are now views of the atlas: a texture set is held in memory once
        storage = atlas.texels.untyped_storage().data_ptr()
        assert all(lv.untyped_storage().data_ptr() == storage for lv in self.TEXTURES[5].levels)

    def test_cached_per_texture_set(self):
        assert texture_atlas(self.TEXTURES) is texture_atlas(dict(self.TEXTURES))
        own = {**self.TEXTURES, 3: MipTexture(torch.rand(3, 8, 8), (1.0, 1.0))}
        assert texture_atlas(own) is not texture_atlas(self.TEXTURES)

    def test_scene_textures_keep_their_atlas_across_frames(self):
        from torchflow.scene.textures import Texture

        scene = wall_scene()
        scene = Scene(scene.objects, scene.camera, 1, textures={3: Texture(torch.rand(3, 4, 6), (3.0, 2.0))})
        first, second = mip_textures(scene.textures, "cpu"), mip_textures(scene.textures, "cpu")
        assert first[3] is second[3] and first[3].width == 6
        assert texture_atlas(first) is texture_atlas(second)

    def test_material_without_texture(self):
        atlas = texture_atlas(self.TEXTURES)
        for material in (4, 9, -1):
            with pytest.raises(ValueError, match=f"material {material}"):
                atlas.slots_of(torch.tensor([0, material]))

    def test_gradient_of_bilinear_weights_is_the_texel_slope(self):
        image = torch.zeros(3, 1, 4)
        image[:, 0] = torch.tensor([0.0, 1.0, 3.0, 2.0])
        texture = MipTexture(image, (4.0, 1.0))  # one texel per metre along u
        uv = torch.tensor([[1.8, 0.5], [2.1, 0.5], [4.2, 0.5]], dtype=torch.float64, requires_grad=True)
        out = texture.sample(uv, torch.zeros(3))
        out[:, 0].sum().backward()
        # between the centres of texels 1 and 2 the slope is 3 - 1; past the last centre it wraps: 0 - 2
        torch.testing.assert_close(uv.grad[:, 0], torch.tensor([2.0, 2.0, -2.0], dtype=torch.float64))
        assert torch.all(uv.grad[:, 1] == 0)


class TestFilter:
    def test_zero_sigma_is_identity_and_constants_stay(self):
        image = torch.rand(3, 10, 12)
        assert torch.equal(gaussian_filter(image, 0.0), image)
        torch.testing.assert_close(
            gaussian_filter(torch.full((3, 10, 12), 0.4), 0.8), torch.full((3, 10, 12), 0.4)
        )

    def test_negative_sigma(self):
        with pytest.raises(ValueError, match="sigma"):
            gaussian_filter(torch.rand(3, 4, 4), -1.0)

    @pytest.mark.parametrize("sigma", [-1.0, float("nan"), float("inf"), "1"])
    def test_render_image_names_filter_sigma_before_rendering(self, sigma, monkeypatch):
        scene = paper_sequence("S1T1", size=(24, 32))
        monkeypatch.setattr(image_module, "shade", None)  # nothing may be shaded first
        with pytest.raises(ValueError, match="filter_sigma"):
            render_image(FrameView.of(scene, 0), supersample=1, filter_sigma=sigma)

    def test_render_image_takes_the_old_blur_sigma_with_a_warning(self):
        scene = paper_sequence("S1T1", size=(24, 32))
        view = FrameView.of(scene, 0)
        expected = render_image(view, supersample=1, filter_sigma=2.0)
        with pytest.warns(DeprecationWarning, match="filter_sigma"):
            old = render_image(view, supersample=1, blur_sigma=2.0)
        assert torch.equal(old, expected)
        assert not torch.equal(expected, render_image(view, supersample=1))
        with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match="not both"):
            render_image(view, supersample=1, blur_sigma=2.0, filter_sigma=0.5)

    def test_default_filter_sigma_is_the_default(self):
        scene = paper_sequence("S1T1", size=(24, 32))
        view = FrameView.of(scene, 0)
        assert torch.equal(
            render_image(view, supersample=1),
            render_image(view, supersample=1, filter_sigma=DEFAULT_FILTER_SIGMA),
        )

    def test_equals_a_two_dimensional_gaussian(self):
        image, sigma = torch.rand(3, 12, 15, dtype=torch.float64), 0.8
        radius = math.ceil(3 * sigma)
        x = torch.arange(-radius, radius + 1, dtype=torch.float64)
        kernel = torch.exp(-(x[:, None] ** 2 + x[None, :] ** 2) / (2 * sigma**2))
        padded = F.pad(image[None], (radius,) * 4, mode="reflect").transpose(0, 1)
        expected = F.conv2d(padded, (kernel / kernel.sum())[None, None])[:, 0]
        torch.testing.assert_close(gaussian_filter(image, sigma), expected, rtol=0, atol=1e-12)


class TestRenderedImages:
    def test_images_shape_range_and_reproducibility(self):
        scene = paper_sequence("complex-S2T3", size=(120, 160))
        a = render_pair(scene, 1, outputs=("image1", "image2"))
        b = render_pair(scene, 1, outputs=("image1", "image2"))
        for key in ("image1", "image2"):
            assert a[key].shape == (3, 120, 160) and a[key].dtype == torch.float32
            assert float(a[key].min()) >= 0 and float(a[key].max()) <= 1
            assert torch.equal(a[key], b[key])
        assert not torch.equal(a["image1"], a["image2"])

    def test_texture_changes_images_not_flow(self):
        t1 = render_pair(paper_sequence("S2T1", size=(120, 160)), 0, outputs=("flow", "image1"))
        t4 = render_pair(paper_sequence("S2T4", size=(120, 160)), 0, outputs=("flow", "image1"))
        assert torch.equal(torch.nan_to_num(t1["flow"]), torch.nan_to_num(t4["flow"]))
        assert not torch.equal(t1["image1"], t4["image1"])

    def test_bad_supersample(self):
        with pytest.raises(ValueError, match="supersample"):
            render_pair(paper_sequence("S1T1", size=(60, 80)), 0, outputs=("image1",), supersample=3)

    @pytest.mark.parametrize("name", sorted(PAPER_NRMSE))
    def test_back_warp_beats_the_paper(self, name):
        pair = render_pair(paper_sequence(name), 0, outputs=("flow", "valid", "image1", "image2"))
        warped, mask = backward_warp(pair["image2"], pair["flow"], pair["valid"])
        assert mask.float().mean() > 0.8
        assert nrmse(pair["image1"], warped, mask) < PAPER_NRMSE[name]


class TestAgainstTheReferenceSampler:
    @pytest.mark.parametrize("supersample", [1, 2])
    def test_paper_frame_matches(self, supersample, monkeypatch):
        # full supersampling: the stand-in samples `mips`, not the box-filtered pyramid adaptive mode adds
        scene = paper_sequence("complex-S4T4")
        mips = mip_textures(scene.textures, "cpu")
        options = dict(supersample=supersample, supersample_mode="full")
        image = render_image(FrameView.of(scene, 0), mips, **options)
        monkeypatch.setattr(TextureAtlas, "sample_planar", reference_sample_planar(mips))
        expected = render_image(FrameView.of(scene, 0), mips, **options)
        # float32 atlas coordinates place a lookup within ~2e-4 texel (TextureAtlas): a few 1e-5 of colour
        # for these textures, 1/40 of an 8-bit step
        assert float((image - expected).abs().max()) < 1e-4


class TestShadingPaths:
    def test_same_image_with_and_without_autograd(self):
        scene = paper_sequence("complex-S2T3", size=(120, 160))
        mips = mip_textures(scene.textures, "cpu")
        pose = scene.camera_pose(2).clone().requires_grad_(True)
        with_grad = render_image(FrameView.of(scene, 2, camera_pose=pose), mips, supersample=1)
        assert with_grad.requires_grad
        with torch.no_grad():
            without = render_image(FrameView.of(scene, 2, camera_pose=pose), mips, supersample=1)
        assert torch.equal(with_grad.detach(), without)
        assert torch.equal(without, render_image(FrameView.of(scene, 2), mips, supersample=1))

    def test_only_visible_faces_need_a_texture(self):
        scene = wall_scene()
        mips = mip_textures(scene.textures, "cpu")
        without_road = {m: t for m, t in mips.items() if m != Material.ROAD}
        with pytest.raises(ValueError, match=f"material {int(Material.ROAD)}"):
            render_image(FrameView.of(scene, 0), without_road, supersample=1)
        # a face behind the camera (never visible) may lack a texture
        hidden = grid((-5.0, 1.0, 0.5), (0.0, -2.0, 0.0), (0.0, 0.0, 2.0), 1, 1, Material.FACADE)
        both = Scene(scene.objects + (SceneObject("hidden", hidden, 1, Static()),), scene.camera, 1,
                     meta=scene.meta)  # fmt: skip
        no_facade = {m: t for m, t in mips.items() if m != Material.FACADE}
        alone = render_image(FrameView.of(scene, 0), no_facade, supersample=1)
        assert torch.equal(render_image(FrameView.of(both, 0), no_facade, supersample=1), alone)

    def test_the_sky_is_the_scenes_lighting(self):
        red = Lighting(sky_horizon=(1.0, 0.0, 0.0), sky_zenith=(1.0, 0.0, 0.0))
        scene = dataclasses.replace(wall_scene(), objects=(), lighting=red)  # nothing but sky
        image = render_image(FrameView.of(scene, 0), supersample=1)
        expected = torch.tensor([1.0, 0.0, 0.0])[:, None, None].expand_as(image)
        torch.testing.assert_close(image, expected, rtol=0, atol=1e-6)

    def test_a_view_of_sky_only_needs_no_texture(self):
        cam = paper_intrinsics(size=(24, 32))
        verts = torch.tensor([[0.0, 0.0, -1.0], [1.0, 0.0, -1.0], [0.0, 1.0, -1.0]])  # behind the camera
        faces = torch.tensor([[0, 1, 2]])
        camera_T_world = torch.eye(4, dtype=torch.float64)
        image = shade(rasterize(verts, faces, cam), verts, faces, torch.zeros(3, 2), torch.tensor([99]), {},
                      camera_T_world, cam)  # fmt: skip
        assert torch.equal(image, sky_image(cam, camera_T_world, Lighting(), "cpu"))

    def test_sky_only_over_the_rows_that_show_some_is_the_whole_sky(self):
        # Street view with the sky on top, and a hole through a wall in the middle rows: every uncovered
        # pixel is exactly the full-image sky, every covered one the shaded surface.
        scene = paper_sequence("S2T1", size=(48, 64))
        mips = mip_textures(scene.textures, "cpu")
        verts = FrameView.of(scene, 3).verts
        faces = scene.geometry.faces
        frags = rasterize(verts, faces, scene.intrinsics)
        camera_T_world = transforms.inverse(scene.camera_pose(3))
        material = scene.geometry.face_material
        holed = frags.face_id.clone()
        holed[0, 20:23, 10:40] = -1  # a band of uncovered pixels below covered rows
        holed_frags = type(frags)(holed, frags.object_id, frags.depth, frags.bary * (holed >= 0)[..., None])
        for fragments in (frags, holed_frags):
            image = shade(fragments, verts, faces, scene.geometry.uv, material, mips, camera_T_world,
                          scene.intrinsics)  # fmt: skip
            sky = sky_image(scene.intrinsics, camera_T_world, Lighting(), "cpu")
            empty = fragments.face_id[0] < 0
            assert 0 < int(empty.any(1).sum()) < 48  # rows with some sky, and rows without
            assert torch.equal(image[:, empty], sky[:, empty])
        covered = holed_frags.face_id[0] >= 0
        covered[18:25] = False  # next to the hole the mip level's uv differences change
        whole = shade(frags, verts, faces, scene.geometry.uv, material, mips, camera_T_world,
                      scene.intrinsics)  # fmt: skip
        assert torch.equal(image[:, covered], whole[:, covered])

    def test_sampling_in_blocks_changes_nothing(self, monkeypatch):
        scene = paper_sequence("complex-S2T3", size=(120, 160))
        mips = mip_textures(scene.textures, "cpu")
        whole = render_image(FrameView.of(scene, 2), mips, supersample=1)
        monkeypatch.setattr(texturing, "SAMPLE_BLOCK", 977)  # ~20 blocks with a short last one
        assert torch.equal(render_image(FrameView.of(scene, 2), mips, supersample=1), whole)

    def test_sky_gradient_in_the_camera_rotation(self):
        scene = wall_scene((12, 16))
        base = transforms.inverse(scene.camera_pose(0))

        def sky(angle):  # pitch the camera about its x axis; the sky is smooth in it
            c, s = torch.cos(angle), torch.sin(angle)
            zero, one = torch.zeros_like(c), torch.ones_like(c)
            pitch = torch.stack((torch.stack((one, zero, zero)), torch.stack((zero, c, -s)),
                                 torch.stack((zero, s, c))))  # fmt: skip
            camera_T_world = torch.cat((pitch @ base[:3], base[3:]))
            return sky_image(scene.intrinsics, camera_T_world, Lighting(), "cpu", torch.float64)

        angle = torch.tensor([0.05], dtype=torch.float64, requires_grad=True)
        image = sky(angle[0])
        assert 0.2 < float(((image[0] > 0.42 + 1e-9) & (image[0] < 0.78 - 1e-9)).double().mean()) < 1
        assert torch.autograd.gradcheck(lambda a: sky(a[0]), (angle,), eps=1e-6, atol=1e-6)


def wall_scene(size=(24, 32), distance: float = 3.0) -> Scene:
    """A road-textured wall filling the view of a camera 1.5 m above ground looking along world x."""
    wall = grid((distance, 4.0, -1.5), (0.0, -8.0, 0.0), (0.0, 0.0, 6.0), 1, 1, Material.ROAD)
    return Scene(
        objects=(SceneObject("wall", wall, 0, Static()),),
        camera=CameraRig(paper_intrinsics(size=size), OnboardCamera(start=(0.0, 0.0, 1.5))),
        num_frames=1,
        meta={"texture": 2},
        textures=default_textures(2),
    )


class TestGradients:
    def shade_wall(self, params, mip_bias=0.0):
        """Image of the wall moved in camera space by (tx, ty, rotation about the optical axis)."""
        scene = wall_scene()
        g = scene.geometry
        base = g.to_camera(scene.camera_T_objects(0))
        c, s = torch.cos(params[2]), torch.sin(params[2])
        zero, one = torch.zeros_like(c), torch.ones_like(c)
        rotation = torch.stack(
            (torch.stack((c, -s, zero)), torch.stack((s, c, zero)), torch.stack((zero, zero, one)))
        )
        verts = base @ rotation.T + torch.cat((params[:2], zero[None]))
        fragments = rasterize(verts, g.faces, scene.intrinsics)
        camera_T_world = transforms.inverse(scene.camera_pose(0))
        mips = mip_textures(scene.textures, "cpu")
        return shade(fragments, verts, g.faces, g.uv, g.face_material, mips, camera_T_world, scene.intrinsics,
                     mip_bias=mip_bias)  # fmt: skip

    def test_view_is_all_wall(self):
        image = self.shade_wall(torch.zeros(3, dtype=torch.float64))
        assert image.dtype == torch.float64 and image.shape == (3, 24, 32)
        scene = wall_scene()
        verts = FrameView.of(scene, 0, dtype=torch.float64).verts
        fragments = rasterize(verts, scene.geometry.faces, scene.intrinsics)
        assert bool(fragments.covered.all())

    def test_gradcheck_pose_of_the_vertices(self, monkeypatch):
        # in-plane motions of a fronto-parallel wall keep every pixel's mip level, which gets no gradient
        monkeypatch.setattr(texturing, "SAMPLE_BLOCK", 200)  # through several blocks of sampling
        params = torch.tensor([0.013, -0.021, 0.004], dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(self.shade_wall, (params,), eps=1e-6, atol=1e-5, fast_mode=True)

    def test_gradient_is_not_zero(self):
        params = torch.zeros(3, dtype=torch.float64, requires_grad=True)
        self.shade_wall(params).sum().backward()
        assert bool(torch.isfinite(params.grad).all()) and float(params.grad[:2].abs().min()) > 1e-2

    def test_camera_translation_gradient_matches_finite_differences(self):
        scene = wall_scene()
        mips = mip_textures(scene.textures, "cpu")
        weights = torch.rand(3, 24, 32, dtype=torch.float64)
        base = scene.camera_pose(0)

        def loss(offset):  # the wall is magnified at mip_bias -8: level 0 everywhere, so no level changes
            pose = base + F.pad(offset[:, None], (3, 0, 0, 1))
            view = FrameView.of(scene, 0, camera_pose=pose, dtype=torch.float64)
            image = render_image(view, mips, supersample=1, mip_bias=-8.0)
            return (image * weights).sum()

        offset = torch.tensor([0.002, -0.003, 0.001], dtype=torch.float64, requires_grad=True)
        loss(offset).backward()
        step = 1e-6
        numeric = torch.stack([(loss(offset.detach() + d) - loss(offset.detach() - d)) / (2 * step)
                               for d in torch.eye(3, dtype=torch.float64) * step])  # fmt: skip
        assert float(offset.grad.abs().min()) > 0.1  # depth changes the image least
        torch.testing.assert_close(offset.grad, numeric, rtol=1e-5, atol=1e-6)


class TestCameraPose:
    def test_scene_pose_gives_the_same_image(self):
        scene = paper_sequence("complex-S2T3", size=(60, 80))
        mips = mip_textures(scene.textures, "cpu")
        default = render_image(FrameView.of(scene, 3), mips, supersample=1)
        given = render_image(FrameView.of(scene, 3, camera_pose=scene.camera_pose(3)), mips, supersample=1)
        assert torch.equal(default, given)
        moved = scene.camera_pose(3).clone()
        moved[:3, 3] += torch.tensor([0.0, 0.0, 0.3], dtype=torch.float64)
        moved_image = render_image(FrameView.of(scene, 3, camera_pose=moved), mips, supersample=1)
        assert not torch.equal(default, moved_image)

    def test_bad_camera_pose_and_dtype(self):
        scene = wall_scene()
        mips = mip_textures(scene.textures, "cpu")
        for pose in (torch.eye(3), torch.full((4, 4), math.nan), "eye"):
            with pytest.raises(ValueError, match="camera_pose"):
                render_image(FrameView.of(scene, 0, camera_pose=pose), mips)
        with pytest.raises(ValueError, match="dtype"):
            render_image(FrameView.of(scene, 0, dtype=torch.float16), mips)

    def test_fit_the_camera_by_gradient_descent(self):
        scene = wall_scene(size=(24, 32))
        mips = mip_textures(scene.textures, "cpu")
        target = render_image(
            FrameView.of(scene, 0, dtype=torch.float64), mips, supersample=1, filter_sigma=2.0
        )
        offset = torch.tensor([0.0, 0.03, -0.02], dtype=torch.float64, requires_grad=True)
        optimiser = torch.optim.Adam([offset], lr=2e-3)
        for _ in range(40):
            pose = scene.camera_pose(0) + F.pad(offset[:, None], (3, 0, 0, 1))
            view = FrameView.of(scene, 0, camera_pose=pose, dtype=torch.float64)
            image = render_image(view, mips, supersample=1, filter_sigma=2.0)
            optimiser.zero_grad()
            ((image - target) ** 2).mean().backward()
            optimiser.step()
        assert float(offset.detach()[1:].abs().max()) < 0.01


class TestSilhouettes:
    """render_image(silhouettes=True): the outline's motion is in the gradient."""

    def scene(self):
        # a 2 m × 2 m panel 3 m ahead, in front of the sky
        panel = grid((3.0, 1.0, 0.5), (0.0, -2.0, 0.0), (0.0, 0.0, 2.0), 1, 1, Material.ROAD)
        return Scene(
            objects=(SceneObject("panel", panel, 0, Static()),),
            camera=CameraRig(paper_intrinsics(size=(24, 32)), OnboardCamera(start=(0.0, 0.0, 1.5))),
            num_frames=1,
            meta={"texture": 2},
            textures=default_textures(2),
        )

    def gradients(self, silhouettes: bool):
        """(autograd, central differences of the blended image) of a weighted image sum with respect to
        the camera's lateral and vertical position; level 0 everywhere (mip_bias -8), no blur."""
        scene = self.scene()
        mips = mip_textures(scene.textures, "cpu")
        weights = torch.rand(3, 24, 32, dtype=torch.float64, generator=torch.Generator().manual_seed(1))

        def loss(offset, blend=True):
            shift = torch.cat((torch.zeros(1, dtype=offset.dtype), offset))
            pose = scene.camera_pose(0) + F.pad(shift[:, None], (3, 0, 0, 1))
            view = FrameView.of(scene, 0, camera_pose=pose, dtype=torch.float64)
            image = render_image(
                view, mips, supersample=1, mip_bias=-8.0, filter_sigma=0.0, silhouettes=blend
            )
            return (image * weights).sum()

        offset = torch.tensor([0.0123, -0.0071], dtype=torch.float64, requires_grad=True)
        loss(offset, blend=silhouettes).backward()
        step = 1e-7  # the blended image is continuous: central differences of it are its derivative
        numeric = torch.stack([(loss(offset.detach() + d) - loss(offset.detach() - d)) / (2 * step)
                               for d in torch.eye(2, dtype=torch.float64) * step])  # fmt: skip
        return offset.grad, numeric

    def test_gradient_matches_finite_differences_of_the_blended_image(self):
        grad, numeric = self.gradients(silhouettes=True)
        torch.testing.assert_close(grad, numeric, rtol=1e-4, atol=1e-6)

    def test_without_it_the_outline_term_is_missing(self):
        grad, numeric = self.gradients(silhouettes=False)
        assert float((grad - numeric).abs().max()) > 0.3 * float(numeric.abs().max())

    def test_off_by_default_and_same_colours_inside(self):
        scene = self.scene()
        mips = mip_textures(scene.textures, "cpu")
        plain = render_image(FrameView.of(scene, 0), mips, supersample=1, filter_sigma=0.0)
        blended = render_image(
            FrameView.of(scene, 0), mips, supersample=1, filter_sigma=0.0, silhouettes=True
        )
        changed = (plain != blended).any(0)
        assert 0 < int(changed.sum()) < 0.25 * changed.numel()  # only along the panel's outline
