"""Extreme geometry: slivers, sub-pixel triangles, a 10 km ground plane, depth 1e5, coincident faces,
back faces, and zero-area or repeated-vertex triangles. Nothing may give NaN; coverage stays watertight."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tests.extreme.helpers import (
    SMALL,
    assert_no_nan_where_valid,
    camera_pose,
    homography_flow,
    pixel_centres,
    scene_of,
    two_poses,
)
from tests.raster.helpers import EDGE_TOL_PX, assert_matches_reference, coverage_per_face
from tests.raster.reference import edge_distance, polygon_coverage, project
from torchflow import rasterize
from torchflow.scene import primitives, transforms
from torchflow.scene.scene import SceneObject
from torchflow.truth import render_pair
from torchflow.view import FrameView

DTYPES = [torch.float32, torch.float64]


def lift(points_uv, depth, cam=SMALL):
    """Camera-space points (N, 3) float64 at `depth` that project to pixel coordinates (N, 2)."""
    uv = torch.as_tensor(points_uv, dtype=torch.float64)
    z = torch.as_tensor(depth, dtype=torch.float64).expand(uv.shape[0])
    return torch.stack(((uv[:, 0] - cam.cx) / cam.fx * z, (uv[:, 1] - cam.cy) / cam.fy * z, z), 1)


def assert_finite_fragments(frags):
    covered = frags.covered
    assert not bool(torch.isnan(frags.depth).any()) and not bool(torch.isnan(frags.bary).any())
    assert bool(torch.isposinf(frags.depth[~covered]).all()) and bool((frags.bary[~covered] == 0).all())
    assert bool(torch.isfinite(frags.depth[covered]).all())


class TestSlivers:
    SLIVER_UV = [(2.3, 10.5 - 2.9e-5), (60.3, 10.5 - 2.9e-5), (60.3, 10.5 + 2.9e-5)]  # 58 × 5.8e-5 px

    def test_aspect_ratio_1e6_matches_reference_float64(self):
        verts = lift(self.SLIVER_UV, 2.0)  # straddles the pixel-centre row v = 10.5
        faces = torch.tensor([[0, 1, 2]])
        frags = rasterize(verts, faces, SMALL)
        assert frags.covered.sum() > 20
        assert_finite_fragments(frags)
        assert_matches_reference(frags, 0, verts, faces, SMALL)

    def test_aspect_ratio_1e6_float32_coverage_matches_float64(self):
        verts = lift(self.SLIVER_UV, 2.0)
        faces = torch.tensor([[0, 1, 2]])
        f32 = rasterize(verts.float(), faces, SMALL)
        assert_finite_fragments(f32)
        assert torch.equal(f32.face_id, rasterize(verts.float().double(), faces, SMALL).face_id)
        # barycentrics across a 5.8e-5 px width are ill-conditioned by the float32 rounding of the pixel
        # rays themselves (~4e-7 px here), so only their sum is checked
        assert float((f32.bary[f32.covered].sum(-1) - 1).abs().max()) < 1e-5

    def test_aspect_ratio_1e6_float32_depth_stays_between_the_vertex_depths(self):
        verts = lift(self.SLIVER_UV, 2.0)  # every vertex at z = 2 (exact in float32): the plane is z = 2
        frags = rasterize(verts.float(), torch.tensor([[0, 1, 2]]), SMALL)
        depth = frags.depth[frags.covered].double()
        assert depth.numel() > 20
        assert float(((depth - 2.0) / 2.0).abs().max()) < 1e-5

    def test_sliver_fan_is_watertight(self):
        # a fan from one apex over a base split at points 1e-6 px apart: slivers of aspect ratio ~1e7
        base = [3.0, 10.0, 10.0 + 1e-6, 20.0, 30.0 - 2e-6, 30.0, 41.0]
        uv = [(32.2, 44.7)] + [(b + 0.1 * k, 2.3) for k, b in enumerate(base)]
        verts = lift(uv, [3.0] + [2.0] * len(base))
        faces = torch.tensor([[0, k + 1, k] for k in range(1, len(base))])
        count = coverage_per_face(verts, faces, SMALL).sum(0)
        assert int(count.max()) <= 1
        frags = rasterize(verts, faces, SMALL)
        assert_finite_fragments(frags)
        assert torch.equal(frags.covered[0], count == 1)
        outline = np.array([uv[0], uv[1], uv[-1]])
        expected = polygon_coverage(outline, SMALL.width, SMALL.height)
        decided = edge_distance(outline, SMALL.width, SMALL.height) > EDGE_TOL_PX
        assert np.array_equal((count.numpy() == 1)[decided], expected[decided])


class TestSubPixelTriangles:
    def plane(self, n, depth=40.0):
        """A fronto-parallel square about 9 px across at `depth`, split into 2·n² triangles."""
        uv = torch.tensor([[27.3, 19.4], [36.6, 19.4], [36.6, 28.9], [27.3, 28.9]])
        verts = lift(uv, depth)
        faces = torch.tensor([[0, 2, 1], [0, 3, 2]])
        fine, fine_faces, _ = primitives.subdivide(verts, faces, n)
        return verts, faces, fine, fine_faces, uv.numpy().astype(np.float64)

    def test_each_triangle_alone_and_all_together_cover_each_centre_once(self):
        verts, faces, fine, fine_faces, outline = self.plane(9)  # 162 triangles of ~0.27 px²
        count = coverage_per_face(fine, fine_faces, SMALL).sum(0)
        assert int(count.max()) <= 1
        decided = edge_distance(outline, SMALL.width, SMALL.height) > EDGE_TOL_PX
        expected = polygon_coverage(outline, SMALL.width, SMALL.height)
        assert np.array_equal((count.numpy() == 1)[decided], expected[decided])

    @pytest.mark.parametrize("dtype", DTYPES)
    def test_many_sub_pixel_triangles_cover_like_the_plane(self, dtype):
        verts, faces, fine, fine_faces, outline = self.plane(60)  # 7,200 triangles of ~0.01 px²
        coarse = rasterize(verts.to(dtype), faces, SMALL)
        dense = rasterize(fine.to(dtype), fine_faces, SMALL)
        assert_finite_fragments(dense)
        decided = torch.from_numpy(edge_distance(outline, SMALL.width, SMALL.height) > EDGE_TOL_PX)
        assert torch.equal(dense.covered[0][decided], coarse.covered[0][decided])
        both = dense.covered[0] & coarse.covered[0]
        tol = 1e-12 if dtype == torch.float64 else 1e-5  # float32: observed 3.8e-6
        assert float(((dense.depth[0] - 40.0) / 40.0)[both].abs().max()) < tol


class TestHugeAndFarGeometry:
    @pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-9), (torch.float32, 1e-4)])
    def test_10km_ground_plane_depth_is_the_closed_form(self, dtype, tol):
        road = primitives.grid((-5000.0, -5000.0, 0.0), (10000.0, 0, 0), (0, 10000.0, 0), 1, 1)
        scene = scene_of(two_poses(camera_pose(), camera_pose()), [SceneObject("road", road, 0)])
        frags = rasterize(FrameView.of(scene, 0, dtype=dtype).verts, scene.geometry.faces, SMALL)
        assert_finite_fragments(frags)
        _, vv = pixel_centres(SMALL)
        ry = (vv - SMALL.cy) / SMALL.fy
        expected = torch.where(ry > 0, 1.5 / ry, math.inf)
        assert torch.equal(frags.covered[0], ry > 0)
        rel = ((frags.depth[0].double() - expected) / expected)[ry > 0].abs()
        assert float(rel.max()) < tol

    def test_10km_ground_plane_flow_is_the_plane_homography(self):
        road = primitives.grid((-5000.0, -5000.0, 0.0), (10000.0, 0, 0), (0, 10000.0, 0), 1, 1)
        start, end = camera_pose(pitch=-5.0), camera_pose((1.2, 0.2, 1.5), yaw=0.5, pitch=-5.0)
        scene = scene_of(two_poses(start, end), [SceneObject("road", road, 0)])
        out = render_pair(scene, 0)
        assert_no_nan_where_valid(out)
        motion = transforms.inverse(end) @ start
        c0 = transforms.inverse(start)
        n = c0[:3, :3] @ torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
        h = SMALL.K @ (motion[:3, :3] + torch.outer(motion[:3, 3], n) / float(n @ c0[:3, 3]))
        h = h @ torch.linalg.inv(SMALL.K)
        valid = out["valid"]
        assert valid.float().mean() > 0.3
        assert float((out["flow"].double() - homography_flow(h, SMALL)).abs()[:, valid].max()) < 1e-3

    @pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-12), (torch.float32, 1e-6)])
    def test_geometry_at_depth_1e5(self, dtype, tol):
        uv = [(5.2, 3.1), (60.7, 9.9), (20.4, 45.3)]
        verts = lift(uv, [1e5, 1.2e5, 0.9e5]).to(dtype)
        faces = torch.tensor([[0, 1, 2]])
        frags = rasterize(verts, faces, SMALL)
        assert_finite_fragments(frags)
        assert_matches_reference(frags, 0, verts, faces, SMALL)
        flat = rasterize(lift(uv, 1e5).to(dtype), faces, SMALL)
        rel = ((flat.depth[0].double() - 1e5) / 1e5)[flat.covered[0]].abs()
        assert float(rel.max()) < tol

    @pytest.mark.parametrize("scale", [1e20, 1e-6])
    def test_float32_extremes_of_scale_stay_finite(self, scale):
        # near has a floor of 1e-9 m (rasterize.MIN_NEAR), so the smallest scene here is micrometres
        verts = torch.tensor([[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 3.0]]) * scale
        frags = rasterize(verts, torch.tensor([[0, 1, 2]]), SMALL, near=1e-9)
        assert frags.covered.sum() > 100
        assert_finite_fragments(frags)
        # the plane is z = 2.5 + y / 2 (scaled); the ray through pixel (32, 24) has ry = 0.5 / fy
        expected = 2.5 / (1 - 0.5 * 0.5 / SMALL.fy)
        rel = (frags.depth[0, 24, 32].double() / scale - expected).abs() / expected
        assert float(rel) < 1e-6


class TestCoincidentFaces:
    @pytest.mark.parametrize("dtype", DTYPES)
    @pytest.mark.parametrize("depth_scale", [1.0, 3e4])
    @pytest.mark.parametrize("order", ["same", "rotated", "reversed"])
    def test_lower_face_id_wins_everywhere(self, dtype, depth_scale, order):
        tri = torch.tensor([[-1.0, -1.0, 3.0], [1.5, -1.0, 3.5], [0.0, 1.2, 4.0]], dtype=torch.float64)
        verts = torch.cat((tri, tri)) * depth_scale
        second = {"same": [3, 4, 5], "rotated": [4, 5, 3], "reversed": [3, 5, 4]}[order]
        for faces, winner in ((torch.tensor([[0, 1, 2], second]), 0), (torch.tensor([second, [0, 1, 2]]), 0)):
            frags = rasterize(verts.to(dtype), faces, SMALL)
            assert frags.covered.sum() > 100
            assert set(frags.face_id[0].unique().tolist()) == {-1, winner}

    def test_overlapping_coplanar_faces_go_to_the_lower_id_in_the_overlap(self):
        def plane(uv):
            return lift(uv, 5.0)

        a = plane([(3.1, 3.3), (50.2, 5.7), (10.4, 44.1)])
        b = plane([(60.3, 2.2), (55.9, 46.5), (6.6, 30.8)])
        verts = torch.cat((a, b))
        for first, second in ((0, 1), (1, 0)):
            faces = torch.tensor([[0, 1, 2], [3, 4, 5]])[[first, second]]
            frags = rasterize(verts, faces, SMALL)
            alone = [rasterize(verts, faces[k : k + 1], SMALL).covered[0] for k in range(2)]
            overlap = alone[0] & alone[1]
            assert overlap.sum() > 50
            assert bool((frags.face_id[0][overlap] == 0).all())


class TestBackFaces:
    @pytest.mark.parametrize("dtype", DTYPES)
    @pytest.mark.parametrize("cull", [False, True])
    def test_box_from_outside(self, dtype, cull):
        box = primitives.box((0.4, -0.3, 6.0), (2.0, 1.5, 3.0))
        verts = box.verts.to(dtype)
        frags = rasterize(verts, box.faces, SMALL, cull_backfaces=cull)
        assert_finite_fragments(frags)
        assert_matches_reference(frags, 0, verts, box.faces, SMALL, cull_backfaces=cull)

    def test_culling_a_closed_box_seen_from_outside_changes_nothing(self):
        box = primitives.box((0.4, -0.3, 6.0), (2.0, 1.5, 3.0))
        a = rasterize(box.verts, box.faces, SMALL)
        b = rasterize(box.verts, box.faces, SMALL, cull_backfaces=True)
        assert torch.equal(a.face_id, b.face_id) and torch.equal(a.depth, b.depth)

    def test_single_back_face(self):
        verts = lift([(5.2, 3.1), (60.7, 9.9), (20.4, 45.3)], 2.0)  # clockwise as seen: a back face
        back, front = torch.tensor([[0, 1, 2]]), torch.tensor([[0, 2, 1]])
        seen = rasterize(verts, back, SMALL)
        assert seen.covered.sum() > 100
        assert_finite_fragments(seen)
        assert not bool(rasterize(verts, back, SMALL, cull_backfaces=True).covered.any())
        assert torch.equal(rasterize(verts, front, SMALL, cull_backfaces=True).face_id, seen.face_id)


class TestDegenerateFaces:
    CASES = {
        "repeated_vertex": [[0, 0, 1]],
        "all_the_same": [[2, 2, 2]],
        "collinear": [[0, 1, 3]],
        "edge_on_through_the_camera": [[4, 5, 6]],
    }
    VERTS = torch.tensor(
        [
            [-1.0, -0.5, 2.0],
            [1.0, 0.5, 2.0],
            [0.0, 1.0, 3.0],
            [3.0, 1.5, 2.0],  # on the line through vertices 0 and 1
            [0.0, -1.0, 1.0],  # 4, 5, 6 lie in the plane x = 0 through the camera centre
            [0.0, 1.0, 1.0],
            [0.0, 0.0, 4.0],
        ],
        dtype=torch.float64,
    )

    @pytest.mark.parametrize("dtype", DTYPES)
    @pytest.mark.parametrize("case", list(CASES))
    def test_covers_nothing_and_gives_no_nan(self, dtype, case):
        frags = rasterize(self.VERTS.to(dtype), torch.tensor(self.CASES[case]), SMALL)
        assert not bool(frags.covered.any())
        assert_finite_fragments(frags)

    @pytest.mark.parametrize("dtype", DTYPES)
    def test_degenerate_faces_inside_a_mesh_keep_it_watertight(self, dtype):
        grid = primitives.grid((-1.5, -1.0, 3.0), (3.0, 0, 0), (0, 2.0, 0.5), 4, 3)
        degenerate = torch.tensor([[0, 0, 1], [5, 6, 6], [7, 7, 7], [0, 1, 2]])  # last: collinear row
        faces = torch.cat((degenerate, grid.faces))
        verts = grid.verts.to(dtype)
        with_degenerate = rasterize(verts, faces, SMALL)
        without = rasterize(verts, grid.faces, SMALL)
        assert_finite_fragments(with_degenerate)
        assert torch.equal(
            with_degenerate.face_id[0], torch.where(without.covered[0], without.face_id[0] + 4, -1)
        )
        count = coverage_per_face(verts, faces, SMALL).sum(0)
        assert int(count.max()) <= 1
        outline = project(grid.verts[[0, 16, 19, 3]].numpy(), SMALL)
        decided = edge_distance(outline, SMALL.width, SMALL.height) > EDGE_TOL_PX
        expected = polygon_coverage(outline, SMALL.width, SMALL.height)
        assert np.array_equal((count.numpy() == 1)[decided], expected[decided])
