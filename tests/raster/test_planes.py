"""Tests of the plane set-up other rooms share (`torchflow.raster.planes`) and of the pixel rays they use
(`torchflow.camera.normalised_ray`, `Intrinsics.ray`, `Intrinsics.centre_rays`)."""

from __future__ import annotations

import torch

import torchflow.raster as raster
from torchflow import Intrinsics, rasterize
from torchflow.camera import normalised_ray
from torchflow.raster import face_plane, inverse_depth_plane, plane_hits, ray_plane_coefficients

CAM = Intrinsics(fx=20.0, fy=24.0, cx=12.5, cy=9.0, width=24, height=20)
TRIANGLE = torch.tensor([[-1.0, -1.0, 2.0], [1.5, -0.5, 3.0], [0.0, 1.0, 2.5]], dtype=torch.float64)


def corners(verts):
    return tuple(tuple(verts[k, c] for k in range(3)) for c in range(3))  # (px, py, pz), three each


class TestRays:
    def test_ray_is_the_inverse_of_project(self):
        points = torch.tensor([[0.3, -0.2, 2.0], [-1.0, 0.5, 7.0]], dtype=torch.float64)
        uv = CAM.project(points)
        rx, ry = CAM.ray(uv[:, 0], uv[:, 1])
        torch.testing.assert_close(
            torch.stack((rx, ry), 1), points[:, :2] / points[:, 2:], rtol=0, atol=1e-15
        )

    def test_one_formula_everywhere(self):
        u, v = torch.tensor([0.5, 3.25]), torch.tensor([7.5, 1.0])
        rx, ry = normalised_ray(u, v, CAM.fx, CAM.fy, CAM.cx, CAM.cy)
        assert torch.equal(rx, (u - CAM.cx) / CAM.fx) and torch.equal(ry, (v - CAM.cy) / CAM.fy)
        assert all(torch.equal(a, b) for a, b in zip(CAM.ray(u, v), (rx, ry), strict=True))

    def test_centre_rays_equal_the_pixel_rays_bit_for_bit(self, device, dtype):
        rx, ry = CAM.pixel_rays(dtype, device)
        row = torch.tensor([0, 19, 7, 7], device=device)
        col = torch.tensor([23, 0, 5, 6], device=device)
        cx, cy = CAM.centre_rays(row, col, dtype)
        assert cx.dtype == cy.dtype == dtype
        assert torch.equal(cx, rx[col]) and torch.equal(cy, ry[row])

    def test_unproject_scales_the_ray(self):
        uv = torch.tensor([[3.5, 2.5], [20.0, 11.0]], dtype=torch.float64)
        depth = torch.tensor([2.0, 0.25], dtype=torch.float64)
        rx, ry = CAM.ray(uv[:, 0], uv[:, 1])
        assert torch.equal(CAM.unproject(uv, depth), torch.stack((rx * depth, ry * depth, depth), 1))


class TestPlanes:
    def test_face_plane_is_the_normal_and_offset(self):
        nx, ny, nz, d = face_plane(*corners(TRIANGLE))
        normal = torch.linalg.cross(TRIANGLE[1] - TRIANGLE[0], TRIANGLE[2] - TRIANGLE[0])
        torch.testing.assert_close(torch.stack((nx, ny, nz)), normal, rtol=0, atol=1e-15)
        torch.testing.assert_close(d, TRIANGLE[0] @ normal, rtol=0, atol=1e-15)

    def test_inverse_depth_plane_gives_one_over_z_at_every_point_of_the_plane(self):
        nx, ny, nz, d = face_plane(*corners(TRIANGLE))
        iz_u, iz_v, iz_0 = inverse_depth_plane(nx, ny, nz, d, CAM.fx, CAM.fy, CAM.cx, CAM.cy)
        weights = torch.tensor(
            [[0.2, 0.3, 0.5], [1.0, 0.0, 0.0], [0.1, 0.8, 0.1], [-0.5, 1.0, 0.5]], dtype=torch.float64
        )
        points = weights @ TRIANGLE  # on the plane, inside and outside the triangle
        uv = CAM.project(points)
        iz = iz_u * uv[:, 0] + iz_v * uv[:, 1] + iz_0
        torch.testing.assert_close(iz, 1 / points[:, 2], rtol=1e-12, atol=0)

    def test_inverse_depth_plane_takes_a_camera_per_face(self):
        nx, ny, nz, d = (t.repeat(2) for t in face_plane(*corners(TRIANGLE)))
        fx = torch.tensor([CAM.fx, 2 * CAM.fx], dtype=torch.float64)
        per_face = inverse_depth_plane(nx, ny, nz, d, fx, CAM.fy, CAM.cx, CAM.cy)
        for k, focal in enumerate(fx.tolist()):
            one = inverse_depth_plane(nx[k], ny[k], nz[k], d[k], focal, CAM.fy, CAM.cx, CAM.cy)
            assert all(torch.equal(a[k], b) for a, b in zip(per_face, one, strict=True))

    def test_plane_hits_are_the_rasteriser_s(self, dtype):
        verts = TRIANGLE.to(dtype)
        frags = rasterize(verts, torch.tensor([[0, 1, 2]]), CAM)
        covered = frags.covered[0]
        rx, ry = CAM.pixel_rays(dtype)
        pix_slot = covered.to(torch.int32).view(-1)  # the one face is row 1 of the tables
        coefficients = ray_plane_coefficients(
            *(tuple(verts[k : k + 1, c].double() for c in range(3)) for k in range(3))
        )
        depth, bary = plane_hits(coefficients, pix_slot, rx[None, :], ry[:, None], covered, dtype)
        assert torch.equal(depth, frags.depth[0]) and torch.equal(torch.stack(bary, -1), frags.bary[0])


def test_the_package_exports_what_other_rooms_read():
    for name in ("rasterize_subsamples", "SubsampleFragments", "face_plane", "inverse_depth_plane",
                 "plane_hits", "ray_plane_coefficients", "budget_slices", "CameraBatch", "clip_near",
                 "sort_by_v"):  # fmt: skip
        assert name in raster.__all__ and getattr(raster, name).__doc__
