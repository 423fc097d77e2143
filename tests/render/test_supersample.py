"""Adaptive supersampling: which pixels are refined, their subsample raster, and the images it forms."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from torchflow.evaluation.validate import backward_warp, nrmse
from torchflow.raster import rasterize_subsamples
from torchflow.render import mip_textures, render_image, shade
from torchflow.render.footprint import surface_siblings, uniform_footprints
from torchflow.render.refine import alone_at, refine_mask, surface_ids, surface_map
from torchflow.render.supersample import box_prefiltered, refined_pixels, shade_samples
from torchflow.render.texturing import MipTexture
from torchflow.scene.materials import Material
from torchflow.scene.mesh import Mesh
from torchflow.scene.presets import paper_intrinsics, paper_sequence
from torchflow.scene.primitives import grid
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.textures import default_textures
from torchflow.scene.trajectory import OnboardCamera, Static
from torchflow.truth import render_pair
from torchflow.view import FrameView


def alone_along_an_axis(surface: torch.Tensor) -> torch.Tensor:
    """Reference of `alone_at` over a whole (H, W) surface map: the map padded with a surface of its own."""
    padded = torch.nn.functional.pad(surface, (1, 1, 1, 1), value=-2)
    own = padded[1:-1, 1:-1]
    alone_x = (padded[1:-1, :-2] != own) & (padded[1:-1, 2:] != own)
    alone_y = (padded[:-2, 1:-1] != own) & (padded[2:, 1:-1] != own)
    return alone_x | alone_y


def street(size=(120, 160), frame: int = 2, name: str = "complex-S4T4", **options) -> FrameView:
    return FrameView.of(paper_sequence(name, size=size), frame, **options)


def one_object_scene(*meshes, size=(24, 32)) -> Scene:
    """Meshes of one object seen by a camera 1.5 m above the ground looking along world x."""
    return Scene(
        objects=(SceneObject("thing", Mesh.concatenate(list(meshes)), 0, Static()),),
        camera=CameraRig(paper_intrinsics(size=size), OnboardCamera(start=(0.0, 0.0, 1.5))),
        num_frames=1,
        meta={"texture": 2},
        textures=default_textures(2),
    )


def wall(material=Material.ROAD, cells=6) -> Mesh:
    """A wall 3 m ahead filling the view, split into 2·cells² coplanar triangles."""
    return grid((3.0, 4.0, -1.5), (0.0, -8.0, 0.0), (0.0, 0.0, 6.0), cells, cells, material)


def panel() -> Mesh:
    """A 2 m × 2 m panel 3 m ahead, in front of the sky."""
    return grid((3.0, 1.0, 0.5), (0.0, -2.0, 0.0), (0.0, 0.0, 2.0), 2, 2, Material.ROAD)


def mixed_pixels(view: FrameView, k: int) -> torch.Tensor:
    """(H, W) bool: pixels whose k × k subsamples of the full k× raster show more than one surface."""
    table = torch.cat((torch.tensor([-1]), surface_ids(view.geometry)))
    surface = table[view.fragments(k).face_id[0] + 1]
    height, width = view.intrinsics.height, view.intrinsics.width
    blocks = surface.view(height, k, width, k).permute(0, 2, 1, 3).reshape(height, width, k * k)
    return (blocks != blocks[..., :1]).any(-1)


class TestSurfaceIds:
    def test_coplanar_faces_of_one_material_share_a_surface(self):
        scene = one_object_scene(wall(cells=3))
        assert surface_ids(scene.geometry).unique().numel() == 1

    def test_material_normal_and_offset_split_surfaces(self):
        parts = (
            wall(cells=2),
            grid((3.0, -4.0, -1.5), (0.0, 8.0, 0.0), (0.0, 0.0, 6.0), 1, 1, Material.FACADE),  # material
            grid(
                (5.0, 4.0, -1.5), (0.0, -8.0, 0.0), (0.0, 0.0, 6.0), 1, 1, Material.ROAD
            ),  # parallel, 2 m on
            grid((3.0, 4.0, -1.5), (1.0, 0.0, 0.0), (0.0, 0.0, 6.0), 1, 1, Material.ROAD),  # another normal
        )
        ids = surface_ids(one_object_scene(*parts).geometry)
        assert ids[:8].unique().numel() == 1
        assert len({int(ids[0]), int(ids[8]), int(ids[10]), int(ids[12])}) == 4

    def test_cached_per_geometry(self):
        geometry = one_object_scene(wall()).geometry
        assert surface_ids(geometry) is surface_ids(geometry)


class TestRefineMask:
    def test_a_flat_surface_of_many_triangles_refines_nothing(self):
        view = FrameView.of(one_object_scene(wall(cells=8)), 0)
        assert bool(view.fragments(1).covered.all())
        assert int((view.fragments(1).face_id[0] != view.fragments(1).face_id[0, 0, 0]).sum()) > 50  # seams
        assert not bool(refine_mask(view.fragments(1), surface_ids(view.geometry)).any())
        assert not bool(refined_pixels(view, 2).any())

    def test_a_silhouette_refines_its_edge_pixels(self):
        view = FrameView.of(one_object_scene(panel()), 0)
        marked = refine_mask(view.fragments(1), surface_ids(view.geometry))
        covered = view.fragments(1).covered[0]
        interior = -F.max_pool2d(-covered[None, None].float(), 3, 1, 1)[0, 0] > 0.5
        outline = covered & ~interior
        assert bool(marked[outline].all())  # every panel pixel beside the sky
        for k in (2, 4):
            mixed = mixed_pixels(view, k)
            refined = refined_pixels(view, k)
            assert int(mixed.sum()) > 10
            assert bool(refined[mixed].all())  # every pixel whose subsamples meet the outline
            assert not bool((refined & ~marked).any())  # and only pixels beside it

    def test_alone_along_an_axis(self):
        surface = torch.zeros(5, 6, dtype=torch.int32)
        surface[:, 2] = 7  # a column one pixel thin
        surface[4, 4] = 3  # a pixel alone on the bottom row: so are its neighbours along x there
        alone = alone_along_an_axis(surface)
        expected = torch.zeros(5, 6, dtype=torch.bool)
        expected[:, 2] = True
        expected[4, 3:] = True
        assert torch.equal(alone, expected)
        pixels = torch.tensor([0, 2, 5, 8, 14, 23, 24, 27, 28, 29])  # corners, borders and inside
        assert torch.equal(alone_at(surface, pixels), expected.view(-1)[pixels])
        assert alone_at(surface, pixels[:0]).shape == (0,)

    def test_marks_every_pixel_beside_another_surface(self):
        view = street()
        mask = refine_mask(view.fragments(1), surface_ids(view.geometry))
        table = torch.cat((torch.tensor([-1]), surface_ids(view.geometry)))
        surface = table[view.fragments(1).face_id[0] + 1]
        padded = F.pad(surface[None, None].float(), (1, 1, 1, 1), mode="replicate")
        expected = F.max_pool2d(padded, 3, 1)[0, 0] != -F.max_pool2d(-padded, 3, 1)[0, 0]
        assert torch.equal(mask, expected)


class TestUniformFootprints:
    def test_proven_uniform_pixels_are_uniform(self):
        # boxes and panels, no detail between pixel centres: the proof never errs
        front = grid((4.0, 0.7, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0), 1, 1, Material.FACADE)
        ground = grid((2.0, 3.0, 0.0), (0.0, -6.0, 0.0), (6.0, 0.0, 0.0), 3, 3, Material.ROAD)
        view = FrameView.of(one_object_scene(front, ground, panel(), size=(48, 64)), 0)
        for k in (2, 4):
            marked = refine_mask(view.fragments(1), surface_ids(view.geometry))
            refined = refined_pixels(view, k)
            assert int((marked & ~refined).sum()) > 0.1 * int(marked.sum())  # (pixels at the sky never are)
            assert bool(refined[mixed_pixels(view, k)].all())

    def test_street_view_misses_only_detail_between_centres(self):
        view = street((240, 320))
        mixed = mixed_pixels(view, 2)
        refined = refined_pixels(view, 2)
        marked = refine_mask(view.fragments(1), surface_ids(view.geometry))
        assert int((marked & ~refined).sum()) > 0.4 * int(marked.sum())
        # faces seen edge-on that slip between the 1× centres: 10 of 2485 pixels when written
        assert int((mixed & ~refined).sum()) <= 0.01 * int(mixed.sum())

    def test_no_candidates(self):
        view = street()
        surfaces = surface_ids(view.geometry)
        out = uniform_footprints(torch.zeros(0, dtype=torch.int64), view.fragments(1).face_id[0], view.verts,
                                 view.faces, view.intrinsics, view.near, surfaces,
                                 surface_siblings(view.geometry.faces, surfaces), 2)  # fmt: skip
        assert out.shape == (0,)

    def test_siblings_share_an_edge_and_a_surface(self):
        geometry = one_object_scene(wall(cells=2)).geometry
        siblings = surface_siblings(geometry.faces, surface_ids(geometry))
        assert siblings.shape == (8, 3)
        for face, row in enumerate(siblings.tolist()):
            for edge, other in enumerate(row):
                if other >= 0:
                    ends = {int(geometry.faces[face, edge]), int(geometry.faces[face, (edge + 1) % 3])}
                    assert ends <= set(geometry.faces[other].tolist())
        assert int((siblings >= 0).sum()) == 2 * 8  # a 2 × 2 grid: 8 inner edge sides, each seen twice


class TestRasterizeSubsamples:
    @pytest.mark.parametrize("k", [2, 4])
    def test_equals_the_full_raster_at_the_subsamples(self, k, dtype):
        view = street(dtype=dtype)
        mask = refine_mask(view.fragments(1), surface_ids(view.geometry))
        samples = rasterize_subsamples(view.verts, view.faces, view.intrinsics, mask, k, near=view.near,
                                       face_solid=view.face_solid)  # fmt: skip
        full = view.fragments(k)
        at = samples.row * full.size[1] + samples.col
        assert samples.face_id.numel() == int(mask.sum()) * k * k
        assert torch.equal(samples.face_id, full.face_id.view(-1)[at])
        assert torch.equal(samples.depth, full.depth.view(-1)[at])
        assert torch.equal(samples.bary, full.bary.reshape(-1, 3)[at].T)
        pixel = (samples.row // k) * view.intrinsics.width + samples.col // k  # block order
        assert torch.equal(pixel, mask.view(-1).nonzero().view(-1).repeat_interleave(k * k))

    def test_faces_crossing_the_near_plane_and_small_chunks(self):
        view = street(near=6.0)  # the road and sidewalks cross the near plane
        mask = torch.rand(view.intrinsics.height, view.intrinsics.width) < 0.2
        samples = rasterize_subsamples(view.verts, view.faces, view.intrinsics, mask, 2, near=view.near,
                                       face_solid=view.face_solid, max_chunk_spans=300,
                                       max_chunk_fragments=1000)  # fmt: skip
        full = view.fragments(2)
        at = samples.row * full.size[1] + samples.col
        assert torch.equal(samples.face_id, full.face_id.view(-1)[at])
        assert torch.equal(samples.depth, full.depth.view(-1)[at])

    def test_empty_mask(self):
        view = street()
        samples = rasterize_subsamples(view.verts, view.faces, view.intrinsics,
                                       torch.zeros(120, 160, dtype=torch.bool), 2)  # fmt: skip
        assert samples.face_id.shape == (0,) and samples.bary.shape == (3, 0)

    def test_bad_input(self):
        view = street()
        with pytest.raises(ValueError, match="supersample"):
            rasterize_subsamples(
                view.verts, view.faces, view.intrinsics, torch.ones(120, 160, dtype=torch.bool), 3
            )
        with pytest.raises(ValueError, match="mask"):
            rasterize_subsamples(
                view.verts, view.faces, view.intrinsics, torch.ones(10, 10, dtype=torch.bool), 2
            )

    def test_gradcheck_depth_and_barycentrics(self):
        cam = paper_intrinsics(size=(8, 12))
        verts = torch.tensor([[-0.4, -0.3, 2.0], [0.5, -0.2, 2.2], [0.1, 0.4, 1.9]], dtype=torch.float64)
        faces = torch.tensor([[0, 1, 2]])
        mask = torch.zeros(8, 12, dtype=torch.bool)
        mask[2:6, 3:9] = True

        def fields(v):
            samples = rasterize_subsamples(v, faces, cam, mask, 2)
            covered = samples.face_id >= 0
            return samples.depth[covered], samples.bary[:, covered]

        assert int((rasterize_subsamples(verts, faces, cam, mask, 2).face_id >= 0).sum()) > 20
        assert torch.autograd.gradcheck(fields, (verts.clone().requires_grad_(True),), eps=1e-7, atol=1e-6)


class TestBoxPrefiltered:
    def test_impulse_spreads_as_the_box_of_bilinear_samples(self):
        image = torch.zeros(3, 8, 8)
        image[:, 0, 0] = 1.0  # at a corner: the kernel wraps around
        level = box_prefiltered({0: MipTexture(image, (1.0, 1.0))}, 2)[0].levels[0][0, 0, 1:-1, 1:-1]
        expected = torch.zeros(8, 8)
        for dy, wy in ((-1, 0.25), (0, 0.5), (1, 0.25)):
            for dx, wx in ((-1, 0.25), (0, 0.5), (1, 0.25)):
                expected[dy % 8, dx % 8] = wy * wx
        torch.testing.assert_close(level, expected, rtol=0, atol=1e-7)
        four = box_prefiltered({0: MipTexture(image, (1.0, 1.0))}, 4)[0].levels[0][0, 0, 1:-1, 1:-1]
        torch.testing.assert_close(
            four[0, :4], 0.25 * torch.tensor([0.25, 0.25, 0.125, 0.0]), rtol=0, atol=1e-7
        )

    def test_constant_texture_and_cache(self):
        textures = {0: MipTexture(torch.full((3, 16, 8), 0.3), (1.0, 1.0))}
        filtered = box_prefiltered(textures, 2)
        assert filtered[0] is box_prefiltered(textures, 2)[0] and filtered[0] is not textures[0]
        for level in filtered[0].levels:
            torch.testing.assert_close(level, torch.full_like(level, 0.3))


class TestAdaptiveImage:
    @pytest.mark.parametrize("k", [2, 4])
    def test_made_of_full_subsamples_where_refined_and_one_sample_elsewhere(self, k):
        """The invariant, pixel by pixel, against the dense k× raster."""
        view = street(frame=3)
        scene, geometry = view.scene, view.geometry
        mips = mip_textures(scene.textures)
        filtered = box_prefiltered(mips, k)
        image = render_image(view, mips, supersample=k, filter_sigma=0.0)
        surfaces = surface_ids(geometry)
        one = shade(view.fragments(1), view.verts, view.faces, geometry.uv, geometry.face_material, filtered,
                    view.camera_T_world, view.intrinsics, scene.lighting, face_label=surfaces,
                    mip_bias=-math.log2(k))  # fmt: skip
        refined = refined_pixels(view, k)
        marked = refine_mask(view.fragments(1), surfaces)
        alone = alone_along_an_axis(surface_map(view.fragments(1), surfaces))
        height, width = refined.shape
        assert 0 < int(refined.sum()) < int(marked.sum()) and 0 < int((marked & ~refined & alone).sum())
        # elsewhere: the 1× image, one lookup in the box-filtered pyramid log2 k levels finer, its uv steps
        # within a surface
        assert torch.equal(image[:, ~refined & ~(marked & alone)], one[:, ~refined & ~(marked & alone)])
        # marked, proven uniform and without a step within its surface along an axis: that lookup with the
        # uv steps of the pixel's own face
        uniform = (marked & ~refined & alone).view(-1).nonzero().view(-1)
        bary = view.fragments(1).bary[0].permute(2, 0, 1).reshape(3, -1)[:, uniform]
        face = view.fragments(1).face_id.view(-1)[uniform]
        alone_colours = shade_samples(face, bary, uniform // width, uniform % width, view, filtered,
                                      view.intrinsics, scene.lighting, -math.log2(k))  # fmt: skip
        assert torch.equal(image.reshape(3, -1)[:, uniform], alone_colours)
        # refined: the mean of the k × k subsamples of the dense k× raster
        full = view.fragments(k)
        pixel = refined.view(-1).nonzero().view(-1)
        sub = torch.arange(k * k)
        row = ((pixel // width) * k)[:, None] + sub // k
        col = ((pixel % width) * k)[:, None] + sub % k
        at = (row * width * k + col).view(-1)
        colours = shade_samples(full.face_id.view(-1)[at], full.bary.reshape(-1, 3)[at].T, row.view(-1),
                                col.view(-1), view, mips, view.intrinsics_at(k), scene.lighting,
                                0.0)  # fmt: skip
        torch.testing.assert_close(image.reshape(3, -1)[:, pixel], colours.view(3, -1, k * k).mean(2), rtol=0,
                                   atol=1e-7)  # fmt: skip

    def test_close_to_full_supersampling(self):
        view = street(frame=3)
        adaptive = render_image(view, supersample=2, filter_sigma=0.0)
        full = render_image(view, supersample=2, supersample_mode="full", filter_sigma=0.0)
        refined = refined_pixels(view, 2)
        assert float((adaptive - full).abs().mean()) < 0.01
        # on a silhouette the two differ only by the subsamples' mip levels
        outline = FrameView.of(one_object_scene(panel()), 0)
        a, f = (
            render_image(outline, supersample=2, supersample_mode=m, filter_sigma=0.0)
            for m in ("adaptive", "full")
        )
        on = refined_pixels(outline, 2)
        assert int(on.sum()) > 10 and float((a - f)[:, on].abs().max()) < 0.05
        assert int(refined.sum()) > 0

    def test_back_warp_no_worse_than_full_supersampling(self):
        scene = paper_sequence("complex-S4T4", size=(120, 160))
        pair = render_pair(scene, 0, outputs=("flow", "valid"))
        scores = {}
        for mode in ("adaptive", "full"):
            images = [
                render_image(FrameView.of(scene, f), supersample=2, supersample_mode=mode) for f in (0, 1)
            ]
            warped, mask = backward_warp(images[1], pair["flow"], pair["valid"])
            scores[mode] = nrmse(images[0], warped, mask)
        assert scores["adaptive"] <= scores["full"] * 1.03  # 0.0126 against 0.0129 when written

    def test_k1_and_silhouettes_are_the_full_path(self):
        view = FrameView.of(one_object_scene(panel()), 0)
        for mode in ("adaptive", "full"):
            assert torch.equal(render_image(view, supersample=1, supersample_mode=mode),
                               render_image(view, supersample=1, supersample_mode="full"))  # fmt: skip
        full = render_image(view, supersample=2, supersample_mode="full", silhouettes=True)
        assert torch.equal(render_image(view, supersample=2, silhouettes=True), full)

    def test_bad_mode(self):
        with pytest.raises(ValueError, match="supersample_mode"):
            render_image(FrameView.of(one_object_scene(panel()), 0), supersample=2, supersample_mode="some")

    def test_default_is_adaptive_at_two(self):
        view = street()
        assert torch.equal(render_image(view), render_image(view, supersample=2, supersample_mode="adaptive"))


class TestGradients:
    def pose_loss(self, scene, offset, weights):
        pose = scene.camera_pose(0) + F.pad(offset[:, None], (3, 0, 0, 1))
        view = FrameView.of(scene, 0, camera_pose=pose, dtype=torch.float64)
        image = render_image(view, supersample=2, mip_bias=-8.0, filter_sigma=0.0)
        return (image * weights).sum()

    @pytest.mark.parametrize(
        "meshes", [(wall(cells=3),), (panel(), wall(Material.FACADE, 1))], ids=["wall", "panel"]
    )
    def test_camera_translation_gradient_matches_finite_differences(self, meshes):
        # level 0 everywhere (mip bias -8) and steps too small to move an edge across a sample: the image is
        # smooth in the pose there, and its derivative is the one autograd gives
        scene = one_object_scene(*(m if i == 0 else _moved_back(m) for i, m in enumerate(meshes)))
        weights = torch.rand(3, 24, 32, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
        view = FrameView.of(scene, 0, dtype=torch.float64)
        assert bool(refined_pixels(view, 2).any()) == (len(meshes) > 1)
        offset = torch.tensor([0.002, -0.003, 0.001], dtype=torch.float64, requires_grad=True)
        self.pose_loss(scene, offset, weights).backward()
        step = 1e-7
        numeric = torch.stack([(self.pose_loss(scene, offset.detach() + d, weights)
                                - self.pose_loss(scene, offset.detach() - d, weights)) / (2 * step)
                               for d in torch.eye(3, dtype=torch.float64) * step])  # fmt: skip
        assert float(offset.grad.abs().max()) > 0.1
        torch.testing.assert_close(offset.grad, numeric, rtol=1e-4, atol=1e-5)


def _moved_back(mesh: Mesh) -> Mesh:
    """The mesh 4 m further along the camera's view (world x)."""
    import dataclasses

    return dataclasses.replace(mesh, verts=mesh.verts + torch.tensor([4.0, 0.0, 0.0], dtype=mesh.verts.dtype))


class TestImagesBenchmark:
    def test_rows_per_mode_and_the_image_function_restored(self, capsys):
        from torchflow.tools import bench
        from torchflow.truth import frames as pair

        held = pair.render_image
        rows = bench.bench_images(["S1T1"], [1, 2], [1.0], 1, "cpu", size=(48, 64))
        assert pair.render_image is held
        assert [(row["supersample"], row["mode"]) for row in rows] == [
            (1, "1x"),
            (2, "adaptive"),
            (2, "full"),
        ]
        assert rows[0]["refined_share"] is None and rows[2]["refined_share"] is None
        assert 0 < rows[1]["refined_share"] < 0.5
        assert rows[1]["nrmse"] != rows[2]["nrmse"] and rows[0]["ratio_to_k1"] == 1.0
        assert "adaptive" in capsys.readouterr().out
