"""Tests of `torchflow.raster.antialias`: exact coverage at axis-aligned edges, area and its gradient for
slanted ones, silhouettes only, occlusion, gradcheck, batching and bad input."""

from __future__ import annotations

import pytest
import torch

from torchflow import Intrinsics, rasterize
from torchflow.raster import antialias, edge_topology

CAM = Intrinsics(fx=100.0, fy=100.0, cx=32.0, cy=24.0, width=64, height=48)
Z = 2.0


def to_camera(pixels, z=Z, cam=CAM, dtype=torch.float64):
    """Camera-space vertices that project to the given pixel coordinates (u, v) at depth z."""
    p = torch.as_tensor(pixels, dtype=dtype)
    z = torch.full_like(p[:, 0], z) if not isinstance(z, torch.Tensor) else z.to(dtype)
    return torch.stack(((p[:, 0] - cam.cx) / cam.fx * z, (p[:, 1] - cam.cy) / cam.fy * z, z), 1)


def quad(u0, v0, u1, v1, first=0):
    """Two counter-clockwise triangles (as seen in the image) of the rectangle [u0, u1] × [v0, v1]."""
    pixels = [[u0, v0], [u0, v1], [u1, v1], [u1, v0]]
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]]) + first
    return pixels, faces


def flat_render(verts, faces, face_colors, background=0.0, cam=CAM):
    """Per-face constant colours (C channels) over a background, antialiased."""
    fragments = rasterize(verts, faces, cam)
    table = torch.cat((torch.full_like(face_colors[:1], background), face_colors))
    color = table[fragments.face_id + 1]
    return antialias(color, fragments, verts, faces, cam), color


def area_of(pixels):
    p = pixels
    return 0.5 * ((p[1, 0] - p[0, 0]) * (p[2, 1] - p[0, 1]) - (p[1, 1] - p[0, 1]) * (p[2, 0] - p[0, 0])).abs()


class TestCoverage:
    def test_axis_aligned_edges_get_their_exact_coverage(self):
        pixels, faces = quad(10.3, 5.6, 40.7, 30.2)
        verts = to_camera(pixels)
        out, _ = flat_render(verts, faces, torch.ones(2, 1, dtype=torch.float64))
        image = out[0, ..., 0]
        rows = slice(7, 29)  # away from the corners
        torch.testing.assert_close(image[rows, 10], torch.full((22,), 0.7, dtype=torch.float64))
        torch.testing.assert_close(image[rows, 40], torch.full((22,), 0.7, dtype=torch.float64))
        cols = slice(12, 39)
        torch.testing.assert_close(image[5, cols], torch.full((27,), 0.4, dtype=torch.float64))
        torch.testing.assert_close(image[30, cols], torch.full((27,), 0.2, dtype=torch.float64))
        # inside (across the quad's interior diagonal too) and outside are untouched
        assert (image[7:29, 12:39] == 1).all() and (image[:, :9] == 0).all() and (image[32:] == 0).all()

    def test_interior_edges_are_not_blended(self):
        """The diagonal shared by the quad's two faces is no silhouette: colours stay hard there."""
        pixels, faces = quad(10.3, 5.6, 40.7, 30.2)
        verts = to_camera(pixels)
        out, hard = flat_render(verts, faces, torch.tensor([[1.0], [2.0]], dtype=torch.float64))
        interior = torch.zeros(CAM.height, CAM.width, dtype=torch.bool)
        interior[7:29, 12:39] = True
        assert torch.equal(out[0, interior], hard[0, interior])
        assert (hard[0, interior] == 1).any() and (hard[0, interior] == 2).any()

    def test_split_vertices_are_welded(self):
        """The same quad with its faces' vertices duplicated has the same interior edge."""
        pixels, _ = quad(10.3, 5.6, 40.7, 30.2)
        split = [pixels[0], pixels[1], pixels[2], pixels[0], pixels[2], pixels[3]]
        faces = torch.tensor([[0, 1, 2], [3, 4, 5]])
        verts = to_camera(split)
        out, hard = flat_render(verts, faces, torch.tensor([[1.0], [2.0]], dtype=torch.float64))
        assert torch.equal(out[0, 7:29, 12:39], hard[0, 7:29, 12:39])
        assert edge_topology(faces).neighbour.eq(-1).all()  # without positions, nothing is shared
        assert (edge_topology(faces, verts).neighbour >= 0).sum() == 2

    @pytest.mark.parametrize("seed", range(4))
    def test_slanted_triangle_area_and_its_gradient(self, seed):
        """Sum of a white triangle on black ≈ its area; d sum / d vertex ≈ d area / d vertex (closed form)."""
        gen = torch.Generator().manual_seed(seed)
        centre = torch.tensor([32.0, 24.0], dtype=torch.float64)
        jitter = 0.8 * torch.rand(3, generator=gen, dtype=torch.float64)
        angles = torch.tensor([0.0, 2.094, 4.189], dtype=torch.float64) + jitter
        radius = 14 + 6 * torch.rand(3, generator=gen, dtype=torch.float64)
        pixels = centre + radius[:, None] * torch.stack((torch.cos(angles), torch.sin(angles)), 1)
        pixels = pixels.requires_grad_(True)
        verts = to_camera(pixels)
        faces = torch.tensor([[0, 1, 2]])
        out, hard = flat_render(verts, faces, torch.ones(1, 1, dtype=torch.float64))
        area = area_of(pixels)
        assert abs(float((out.sum() - area).detach())) < 0.01 * float(area.detach())
        assert abs(float((hard.sum() - area).detach())) < 0.05 * float(area.detach())
        grad = torch.autograd.grad(out.sum(), pixels)[0]
        expected = torch.autograd.grad(area, pixels)[0]
        assert float((grad - expected).norm()) < 0.1 * float(expected.norm())

    def test_occluder_edge_blends_the_colour_behind(self):
        """A near quad's vertical edge at x = 30.25 over a far quad: the pixel [30, 31] mixes 1/4 near."""
        near_px, near_faces = quad(10.0, 4.0, 30.25, 40.0)
        far_px, far_faces = quad(5.0, 2.0, 60.0, 44.0, first=4)
        verts = torch.cat((to_camera(near_px, z=2.0), to_camera(far_px, z=5.0)))
        faces = torch.cat((near_faces, far_faces))
        colors = torch.tensor([[1.0], [1.0], [3.0], [3.0]], dtype=torch.float64)
        out, _ = flat_render(verts, faces, colors)
        mixed = torch.full((26,), 0.25 * 1 + 0.75 * 3, dtype=torch.float64)
        torch.testing.assert_close(out[0, 10:36, 30, 0], mixed)
        assert (out[0, 10:36, 31:58, 0] == 3).all() and (out[0, 10:36, 11:30, 0] == 1).all()
        # the far quad's own outline is blended against the background as well
        torch.testing.assert_close(out[0, 10:36, 5, 0], torch.full((26,), 3.0, dtype=torch.float64))


class TestGradients:
    def test_gradcheck_vertices_and_colours(self):
        """float64 gradcheck through the edge positions (two overlapping faces and the background)."""
        base = [[4.15, 3.1], [12.85, 4.55], [7.1, 13.7], [9.3, 1.65], [18.05, 10.85], [10.7, 15.45]]
        z = torch.tensor([2.0, 2.2, 2.1, 3.0, 3.3, 2.9], dtype=torch.float64)
        cam = Intrinsics(fx=20.0, fy=20.0, cx=10.0, cy=8.0, width=20, height=16)
        faces = torch.tensor([[0, 1, 2], [3, 4, 5]])
        verts = to_camera(base, z=z, cam=cam).requires_grad_(True)
        colors = torch.tensor([[0.9, 0.2], [0.1, 0.6]], dtype=torch.float64, requires_grad=True)
        topology = edge_topology(faces)

        def render(v, c):
            fragments = rasterize(v, faces, cam)
            table = torch.cat((torch.tensor([[0.3, 0.4]], dtype=torch.float64), c))
            return antialias(table[fragments.face_id + 1], fragments, v, faces, cam, topology=topology)

        assert torch.autograd.gradcheck(render, (verts, colors), eps=1e-6, atol=1e-6)
        grad = torch.autograd.grad(render(verts, colors).sum(), verts)[0]
        assert (grad[:, :2].abs().sum(1) > 0).all()  # every vertex moves an outline

    def test_faces_through_the_near_plane_are_left_alone_without_nan(self):
        pixels, faces = quad(10.3, 5.6, 40.7, 30.2)
        verts = to_camera(pixels)
        verts = torch.cat((verts, torch.tensor([[0.0, 0.0, -1.0]], dtype=torch.float64)))
        faces = torch.cat((faces, torch.tensor([[0, 4, 1]])))  # a face with a vertex behind the camera
        verts.requires_grad_(True)
        out, _ = flat_render(verts, faces, torch.ones(3, 1, dtype=torch.float64))
        (grad,) = torch.autograd.grad(out.sum(), verts)
        assert torch.isfinite(out).all() and torch.isfinite(grad).all()


class TestShapes:
    def test_batch_equals_items(self):
        pixels, faces = quad(10.3, 5.6, 40.7, 30.2)
        verts = torch.stack((to_camera(pixels), to_camera(pixels, z=3.0) + torch.tensor([0.13, 0.07, 0.0])))
        fragments = rasterize(verts, faces, CAM)
        color = torch.rand(2, CAM.height, CAM.width, 3, dtype=torch.float64)
        batched = antialias(color, fragments, verts, faces, CAM)
        for b in range(2):
            single = antialias(color[b], rasterize(verts[b], faces, CAM), verts[b], faces, CAM)
            torch.testing.assert_close(batched[b], single, rtol=0, atol=1e-12)

    def test_float32(self):
        pixels, faces = quad(10.3, 5.6, 40.7, 30.2)
        verts = to_camera(pixels, dtype=torch.float32)
        fragments = rasterize(verts, faces, CAM)
        color = (fragments.face_id >= 0).to(torch.float32)[..., None]
        out = antialias(color, fragments, verts, faces, CAM)
        assert out.dtype == torch.float32
        torch.testing.assert_close(out[0, 7:29, 10, 0], torch.full((22,), 0.7), atol=1e-5, rtol=0)

    def test_no_silhouette_no_change(self):
        pixels, faces = quad(-5.0, -5.0, 70.0, 60.0)  # covers the whole image
        verts = to_camera(pixels)
        fragments = rasterize(verts, faces, CAM)
        color = torch.rand(1, CAM.height, CAM.width, 3, dtype=torch.float64)
        assert torch.equal(antialias(color, fragments, verts, faces, CAM), color)

    def test_bad_input(self):
        pixels, faces = quad(10.3, 5.6, 40.7, 30.2)
        verts = to_camera(pixels)
        fragments = rasterize(verts, faces, CAM)
        color = torch.zeros(1, CAM.height, CAM.width, 3, dtype=torch.float64)
        with pytest.raises(ValueError, match="color"):
            antialias(color[:, :-1], fragments, verts, faces, CAM)
        with pytest.raises(ValueError, match="color"):
            antialias(color.long(), fragments, verts, faces, CAM)
        with pytest.raises(ValueError, match="verts_cam"):
            antialias(color, fragments, verts[:, :2], faces, CAM)
        with pytest.raises(ValueError, match="intrinsics"):
            antialias(color, fragments, verts, faces, CAM.scaled((24, 32)))
        with pytest.raises(ValueError, match="topology"):
            antialias(color, fragments, verts, faces, CAM, topology=edge_topology(faces[:1]))
        with pytest.raises(ValueError, match="faces"):
            edge_topology(faces.int())


def test_groups_keep_touching_objects_apart():
    """Two quads sharing an edge position weld into one surface, unless they are different groups."""
    left, faces_left = quad(10.3, 5.6, 25.5, 30.2)
    right, faces_right = quad(25.5, 5.6, 40.7, 30.2, first=4)
    verts = to_camera(left + right)
    faces = torch.cat((faces_left, faces_right))
    shared = edge_topology(faces, verts).neighbour
    apart = edge_topology(faces, verts, groups=torch.tensor([0, 0, 0, 0, 1, 1, 1, 1])).neighbour
    assert (shared >= 0).sum() == 6 and (apart >= 0).sum() == 4  # + the shared edge, both ways
    with pytest.raises(ValueError, match="groups"):
        edge_topology(faces, verts, groups=torch.zeros(3, dtype=torch.int64))


def test_bench_case_runs_on_a_paper_view():
    from torchflow.tools.bench import silhouettes_case

    row = silhouettes_case("S1T1", repeats=1, device="cpu")
    assert row["blended_pixels"] > 1000 and row["antialias_ms"] > 0
    assert row["backward_silhouettes_ms"] > 0 and row["triangles"] == 3428
