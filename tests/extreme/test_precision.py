"""Precision: float32 against float64 on the paper's sequences, and gradcheck of the rasteriser's depth
and barycentrics in near-degenerate (but decided) cases."""

from __future__ import annotations

import pytest
import torch

from tests.raster.reference import rasterize_reference
from torchflow import Intrinsics, rasterize
from torchflow.scene.presets import paper_sequence
from torchflow.truth import render_pair

FLOW_TOL_PX = 2e-4  # observed worst 3.0e-5 px at 160×120
MASK_AGREEMENT = 0.999  # observed worst 0.99995 (one pixel of 19,200)
DEPTH_TOL = 5e-5
OUTPUTS = ("flow", "mask", "valid", "flow_backward", "mask_backward", "depth")


def visible_faces(scene, frame, dtype):
    geometry = scene.geometry
    verts = geometry.to_camera(scene.camera_T_objects(frame)).to(dtype)
    return rasterize(verts, geometry.faces, scene.intrinsics).face_id[0]


@pytest.mark.parametrize("name,frame", [("S1T1", 38), ("S4T4", 8), ("complex-S1T1", 4), ("complex-S4T4", 0)])
def test_float32_matches_float64(name, frame):
    """Over pixels valid in both and seeing the same face, flow agrees to FLOW_TOL_PX.

    A few pixels a frame (7-9 of 19,200 here) see another face in float32: silhouette edges of the street
    pass exactly through pixel centres (lines through the vanishing point), so rounding the vertices to
    float32 moves such an edge across the centre. Those pixels are left out of the flow bound and counted
    in the mask agreement.
    """
    scene = paper_sequence(name, size=(120, 160))
    f32 = render_pair(scene, frame, outputs=OUTPUTS, dtype=torch.float32)
    f64 = render_pair(scene, frame, outputs=OUTPUTS, dtype=torch.float64)
    for flow_key, mask_key, source in (
        ("flow", "mask", frame),
        ("flow_backward", "mask_backward", frame + 1),
    ):
        agreement = (f32[mask_key] == f64[mask_key]).float().mean()
        assert float(agreement) >= MASK_AGREEMENT
        same_face = visible_faces(scene, source, torch.float32) == visible_faces(scene, source, torch.float64)
        assert same_face.float().mean() >= MASK_AGREEMENT
        both = (f32[mask_key] == 0) & (f64[mask_key] == 0) & same_face
        assert both.float().mean() > 0.3
        diff = (f32[flow_key].double() - f64[flow_key]).abs()[:, both]
        assert float(diff.max()) < FLOW_TOL_PX, f"{flow_key}: {float(diff.max()):.3g} px"
    surface = torch.isfinite(f64["depth"])
    assert torch.equal(surface, torch.isfinite(f32["depth"]))
    same_face = visible_faces(scene, frame, torch.float32) == visible_faces(scene, frame, torch.float64)
    rel = ((f32["depth"].double() - f64["depth"]) / f64["depth"]).abs()[surface & same_face]
    assert float(rel.max()) < DEPTH_TOL  # observed worst 1.06e-5


def gradcheck_decided(verts, faces, cam, near=0.05, min_margin=1e-3, eps=1e-6, atol=1e-6):
    """gradcheck depth and bary of `rasterize` where no pixel centre is within `min_margin` px of an edge."""
    ref = rasterize_reference(verts.numpy(), faces.numpy(), cam, near=near)
    assert ref.edge_margin.min() > min_margin, "the case must keep every pixel centre away from every edge"
    frags = rasterize(verts, faces, cam, near=near)
    mask = frags.covered
    assert mask.sum() >= 3
    assert torch.equal(frags.face_id[0], torch.from_numpy(ref.face_id))

    def depth_and_bary(v):
        out = rasterize(v, faces, cam, near=near)
        assert torch.equal(out.covered, mask)
        return out.depth[mask], out.bary[mask]

    v = verts.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(depth_and_bary, (v,), eps=eps, atol=atol)


def lift(uv, depth, cam):
    uv = torch.tensor(uv, dtype=torch.float64)
    z = torch.as_tensor(depth, dtype=torch.float64).expand(uv.shape[0])
    return torch.stack(((uv[:, 0] - cam.cx) / cam.fx * z, (uv[:, 1] - cam.cy) / cam.fy * z, z), 1)


class TestGradcheckNearDegenerate:
    CAM = Intrinsics(fx=8.0, fy=8.0, cx=4.1, cy=2.9, width=8, height=6)

    @pytest.mark.parametrize("depth", [1e2, 1e3, 1e4])
    def test_tiny_triangle_far_away(self, depth):
        # ~2.2 px across at `depth` (a triangle of ~0.3 · depth / fx metres), covering a few centres
        uv = [(1.31, 0.77), (5.62, 1.23), (3.07, 4.71)]
        verts = lift(uv, [depth, depth * 1.1, depth * 0.95], self.CAM)
        gradcheck_decided(verts, torch.tensor([[0, 1, 2]]), self.CAM, eps=1e-6 * depth, atol=1e-6)

    @pytest.mark.parametrize("slope", [20.0, 200.0])
    def test_grazing_plane(self, slope):
        # a floor seen at a grazing angle: depth grows by `slope` m per metre of height across the image
        cam = self.CAM
        uv = [(0.23, 0.31), (7.77, 0.26), (4.02, 5.79)]
        ray_y = [(v - cam.cy) / cam.fy for _, v in uv]
        height = 0.4
        depths = [2.0 + slope * (height + ry) for ry in ray_y]
        verts = lift(uv, depths, cam)
        gradcheck_decided(verts, torch.tensor([[0, 1, 2]]), cam)
