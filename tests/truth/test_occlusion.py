"""The occlusion test against an independent float64 ray test over every face.

The reference (`every_face_reference`) intersects the ray to each moved point with every face, in
float64, with barycentrics from signed areas (as tests/raster/reference.py's `ray_hit`), sharing no code
with torchflow. It classifies each point as surely hidden, surely visible, or within 1e-9 of a decision
boundary (an edge, the tolerance, the near plane); the test under check must agree wherever the reference
is sure.
"""

from __future__ import annotations

import math
import time

import pytest
import torch

import torchflow.truth.flow as flow_module
from torchflow import Intrinsics, rasterize
from torchflow.scene import primitives, transforms
from torchflow.scene.presets import paper_sequence
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.trajectory import Keyframes, Static
from torchflow.truth import MASK_OCCLUDED, MASK_VALID, occluded, ray_triangle, render_pair
from torchflow.truth.occluders import solid_back_faces

CAM = Intrinsics(fx=150.0, fy=150.0, cx=80.0, cy=60.0, width=160, height=120)
NEAR = 0.05
TOLERANCE = 1e-3


def every_face_reference(verts, faces, cam, face_src, u, v, z, candidates, tolerance, near, margin=1e-9):
    """(surely hidden, possibly hidden), each (H, W) bool: the occlusion rule against every face.

    A face hides a point when it is not the point's own face, the ray through (u, v) meets it inside its
    triangle (barycentrics >= 0) at a depth in [near, z (1 - tolerance)). "Surely" keeps a margin of 1e-9
    (relative) from every boundary, "possibly" gives it away. Faces are tried against the points inside
    their clipped projection's bounding box (widened by 1e-3 px), one face at a time.
    """
    height, width = candidates.shape
    points = candidates.reshape(-1).nonzero().view(-1)
    pu, pv, pz = (t.reshape(-1)[points].double().cpu() for t in (u, v, z))
    own = face_src.reshape(-1)[points].cpu()
    limit = pz * (1 - tolerance)
    corner = verts.detach().double().cpu()[faces.cpu()]  # F×3×3
    rays = torch.stack(((pu - cam.cx) / cam.fx, (pv - cam.cy) / cam.fy, torch.ones_like(pu)), 1)
    u0, u1, v0, v1 = _clipped_boxes(corner, near, cam)
    order = torch.argsort(pu)
    sorted_u = pu[order]
    sure = torch.zeros(points.numel(), dtype=torch.bool)
    possible = torch.zeros_like(sure)
    for f in (u0 <= u1).nonzero().view(-1).tolist():
        lo = int(torch.searchsorted(sorted_u, u0[f] - 1e-3))
        hi = int(torch.searchsorted(sorted_u, u1[f] + 1e-3, right=True))
        near_box = order[lo:hi]
        near_box = near_box[
            (pv[near_box] >= v0[f] - 1e-3) & (pv[near_box] <= v1[f] + 1e-3) & (own[near_box] != f)
        ]
        if near_box.numel() == 0:
            continue
        a, b, c = corner[f]
        normal = torch.linalg.cross(b - a, c - a)
        r = rays[near_box]
        along = r @ normal
        t = (a @ normal) / along  # camera z of the hit, since r has z = 1
        hit = t[:, None] * r
        area = normal @ normal
        weights = torch.stack(
            [torch.linalg.cross(q - hit, s - hit) @ normal / area for q, s in ((b, c), (c, a), (a, b))], 1
        )
        low = weights.amin(1)
        lim = limit[near_box]
        finite = torch.isfinite(t) & (along != 0)
        sure[near_box] |= finite & (low > margin) & (t > near * (1 + margin)) & (t < lim * (1 - margin))
        possible[near_box] |= finite & (low > -margin) & (t > near * (1 - margin)) & (t < lim * (1 + margin))
    out = []
    for flags in (sure, possible):
        full = torch.zeros(height * width, dtype=torch.bool)
        full[points] = flags
        out.append(full.view(height, width))
    return tuple(out)


def _clipped_boxes(corner, near, cam):
    """Pixel bounding box (u0, u1, v0, v1) of each face's part at z >= near (empty: u0 > u1)."""
    vertices, keep = [], []
    for k in range(3):
        a, b = corner[:, k], corner[:, (k + 1) % 3]
        a_in, b_in = a[:, 2] >= near, b[:, 2] >= near
        vertices.append(a)
        keep.append(a_in)
        cross = a_in != b_in
        t = ((near - a[:, 2]) / torch.where(cross, b[:, 2] - a[:, 2], 1.0)).clamp(0, 1)
        point = a + t[:, None] * (b - a)
        point[:, 2] = near
        vertices.append(point)
        keep.append(cross)
    p, keep = torch.stack(vertices, 1), torch.stack(keep, 1)
    pu = cam.fx * p[..., 0] / p[..., 2].clamp(min=near) + cam.cx
    pv = cam.fy * p[..., 1] / p[..., 2].clamp(min=near) + cam.cy
    inf = float("inf")
    return (
        torch.where(keep, pu, inf).amin(1),
        torch.where(keep, pu, -inf).amax(1),
        torch.where(keep, pv, inf).amin(1),
        torch.where(keep, pv, -inf).amax(1),
    )


def check_against_reference(args, hidden, tolerance=TOLERANCE, near=NEAR):
    """Assert the mask of hidden points agrees with the reference wherever it is sure; returns
    (number surely hidden, number within the margin)."""
    fragments_dst, verts, faces, cam, face_src, u, v, z, candidates = args[:9]
    sure, possible = every_face_reference(verts, faces, cam, face_src, u, v, z, candidates, tolerance, near)
    hidden = hidden.cpu()
    assert not bool((sure & ~hidden).any()), f"{int((sure & ~hidden).sum())} hidden points called valid"
    assert not bool((hidden & ~possible).any()), f"{int((hidden & ~possible).sum())} visible points hidden"
    assert not bool((hidden & ~candidates.cpu()).any())
    return int(sure.sum()), int((possible & ~sure).sum())


def wall_and(occluders, depth=10.0):
    """Camera-space verts/faces: one triangle covering the whole view at z = depth, then `occluders`."""
    wall = torch.tensor([[-1e3, -1e3, depth], [1e3, -1e3, depth], [0.0, 1e3, depth]], dtype=torch.float64)
    verts = [wall]
    faces = [torch.tensor([[0, 1, 2]])]
    for triangle in occluders:
        faces.append(torch.arange(3)[None] + sum(len(t) for t in verts))
        verts.append(torch.as_tensor(triangle, dtype=torch.float64))
    return torch.cat(verts), torch.cat(faces)


def wall_points(depth=10.0, cam=CAM, jitter=0.5, seed=0, dtype=torch.float64):
    """One point of the wall per pixel at a random position within the pixel (as moved points land)."""
    g = torch.Generator().manual_seed(seed)
    rows, cols = torch.meshgrid(torch.arange(cam.height), torch.arange(cam.width), indexing="ij")
    u = cols + 0.5 + (torch.rand(cols.shape, generator=g) * 2 - 1) * jitter
    v = rows + 0.5 + (torch.rand(rows.shape, generator=g) * 2 - 1) * jitter
    u, v = u.clamp(0, cam.width - 1e-6), v.clamp(0, cam.height - 1e-6)
    z = torch.full_like(u, depth)
    return u.to(dtype), v.to(dtype), z.to(dtype)


def run(verts, faces, u, v, z, *, device="cpu", dtype=torch.float64, cam=CAM, face_src=None, **options):
    """`occluded` for points (u, v, z) in front of `verts`, own face 0 (the wall); returns (args, hidden)."""
    verts = verts.to(device=device, dtype=dtype)
    faces = faces.to(device)
    fragments = rasterize(verts, faces, cam, near=NEAR)
    face_src = torch.zeros(u.shape, dtype=torch.int64) if face_src is None else face_src
    candidates = torch.ones(u.shape, dtype=torch.bool)
    args = (fragments, verts, faces, cam, face_src.to(device), u.to(device, dtype), v.to(device, dtype),
            z.to(device, dtype), candidates.to(device), TOLERANCE)  # fmt: skip
    return args, occluded(*args, near=NEAR, **options)


def sliver(u_left, width_px, v_top, v_bottom, depth, cam=CAM):
    """A vertical triangle in the plane z = depth, `width_px` wide at its top, from v_top to v_bottom."""
    x0 = (u_left - cam.cx) / cam.fx * depth
    x1 = (u_left + width_px - cam.cx) / cam.fx * depth
    y0 = (v_top - cam.cy) / cam.fy * depth
    y1 = (v_bottom - cam.cy) / cam.fy * depth
    return [[x0, y0, depth], [x1, y0, depth], [(x0 + x1) / 2, y1, depth]]


class TestOccluded:
    def test_smoke_shapes_and_empty(self, device):
        verts, faces = wall_and([sliver(40.2, 0.4, 10.0, 100.0, 5.0)])
        u, v, z = wall_points()
        args, hidden = run(verts, faces, u, v, z, device=device)
        assert hidden.shape == (CAM.height, CAM.width) and hidden.dtype == torch.bool
        assert hidden.device.type == torch.device(device).type
        none = occluded(*args[:8], torch.zeros_like(args[8]), TOLERANCE)
        assert not bool(none.any())

    def test_positional_call_of_ten_arguments(self):
        verts, faces = wall_and([sliver(40.2, 0.4, 10.0, 100.0, 5.0)])
        u, v, z = wall_points()
        args, hidden = run(verts, faces, u, v, z)
        assert torch.equal(occluded(*args), hidden)  # near defaults to 0.05

    def test_sliver_that_covers_no_pixel_centre(self, device, dtype):
        # 0.4 px wide at its top and narrowing: it lies between the centres of columns 40 and 41
        verts, faces = wall_and([sliver(40.55, 0.4, 10.0, 100.0, 5.0)])
        u, v, z = wall_points()
        args, hidden = run(verts, faces, u, v, z, device=device, dtype=dtype)
        assert not bool((args[0].face_id == 1).any())  # no pixel centre sees it
        surely, unsure = check_against_reference(args, hidden)
        assert surely > 10 and unsure == 0
        assert bool(hidden[10:100, 40].any()) and not bool(hidden[:, :40].any())

    def test_face_seen_edge_on(self, device):
        # a vertical strip from 3 m to 8 m deep whose plane passes 1 mm beside the camera centre: it
        # spans u = 80.019 to 80.05, between the centres of columns 79 and 80
        x = 0.001
        edge_on = [
            [[x, -1.0, 3.0], [x, -1.0, 8.0], [x, 1.0, 3.0]],
            [[x, 1.0, 3.0], [x, -1.0, 8.0], [x, 1.0, 8.0]],
        ]
        verts, faces = wall_and(edge_on)
        vv, uu = torch.meshgrid(
            torch.linspace(15.0, 105.0, 90, dtype=torch.float64),
            torch.linspace(79.95, 80.1, 60, dtype=torch.float64),
            indexing="ij",
        )
        args, hidden = run_points(verts, faces, uu, vv, torch.full_like(uu, 10.0), device)
        assert not bool((args[0].face_id > 0).any())
        surely, unsure = check_against_reference(args, hidden)
        assert surely > 200 and unsure == 0

    def test_object_smaller_than_a_pixel(self, device):
        # a triangle 0.3 px across at 4 m, between four pixel centres
        tiny = sliver(60.6, 0.3, 30.6, 30.9, 4.0)
        verts, faces = wall_and([tiny])
        # points packed around it: a 9 × 9 grid per pixel near (60.7, 30.7)
        g = torch.linspace(60.0, 61.0, 33, dtype=torch.float64)
        h = torch.linspace(30.0, 31.0, 33, dtype=torch.float64)
        vv, uu = torch.meshgrid(h, g, indexing="ij")
        args, hidden = run_points(verts, faces, uu, vv, torch.full_like(uu, 10.0), device)
        surely, unsure = check_against_reference(args, hidden)
        assert not bool((args[0].face_id == 1).any())
        assert surely > 0

    def test_random_slivers_and_small_faces_against_reference(self, device):
        g = torch.Generator().manual_seed(3)
        occluders = []
        for _ in range(150):
            depth = 1.0 + 8.0 * float(torch.rand(1, generator=g))
            centre = torch.rand(2, generator=g) * torch.tensor([200.0, 150.0]) - torch.tensor([20.0, 15.0])
            size = torch.rand(2, generator=g) * torch.tensor([3.0, 20.0])
            angle = float(torch.rand(1, generator=g)) * math.pi
            rot = torch.tensor([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
            local = torch.tensor([[-0.5, -0.5], [0.5, -0.5], [0.0, 0.5]]) * size
            uv = local @ rot.T + centre
            tri = torch.stack(((uv[:, 0] - CAM.cx) / CAM.fx, (uv[:, 1] - CAM.cy) / CAM.fy, torch.ones(3)), 1)
            tri = tri * (depth + torch.rand(3, 1, generator=g) * 0.5)  # slightly tilted, some grazing
            occluders.append(tri.tolist())
        # a few faces crossing the near plane and one behind the camera
        occluders.append([[-0.5, 0.2, -1.0], [0.5, 0.3, 2.0], [0.0, 0.8, 0.02]])
        occluders.append([[-0.5, -0.2, -2.0], [0.5, -0.3, -1.0], [0.0, -0.8, -0.5]])
        verts, faces = wall_and(occluders)
        u, v, z = wall_points(seed=4)
        args, hidden = run(verts, faces, u, v, z, device=device)
        surely, unsure = check_against_reference(args, hidden)
        assert surely > 200 and unsure == 0
        # some of them are faces that no pixel centre sees
        unseen = set(range(1, faces.shape[0])) - set(args[0].face_id.unique().tolist())
        assert len(unseen) > 20

    def test_bounded_blocks_give_the_same_mask(self):
        verts, faces = wall_and([sliver(40.2 + 7 * k, 0.4, 10.0, 100.0, 5.0) for k in range(10)])
        u, v, z = wall_points()
        args, hidden = run(verts, faces, u, v, z)
        small = occluded(*args, near=NEAR, max_faces=3, max_pairs=64)
        assert torch.equal(small, hidden) and bool(hidden.any())


def run_points(verts, faces, u, v, z, device, cam=CAM):
    """`occluded` for points given directly, any number per pixel: they fill the first entries of the
    image-sized inputs, the others are no candidates."""
    verts = verts.to(device)
    fragments = rasterize(verts, faces.to(device), cam, near=NEAR)
    height, width = cam.height, cam.width
    n = u.numel()
    full = [torch.full((height * width,), fill, dtype=torch.float64) for fill in (0.5, 0.5, 10.0)]
    for t, values in zip(full, (u, v, z), strict=True):
        t[:n] = values.reshape(-1)
    candidates = torch.zeros(height * width, dtype=torch.bool)
    candidates[:n] = True
    shape = (height, width)
    face_src = torch.zeros(shape, dtype=torch.int64, device=device)
    points = (t.view(shape).to(device) for t in full)
    args = (
        fragments,
        verts,
        faces.to(device),
        cam,
        face_src,
        *points,
        candidates.view(shape).to(device),
        TOLERANCE,
    )
    return args, occluded(*args, near=NEAR)


class TestRule:
    def test_tolerance_and_near_plane(self):
        u, v, z = wall_points()
        # a plane 0.5 mm in front of the wall: within the tolerance (1e-3 · 10 m = 1 cm), hides nothing
        close = [[-50.0, -50.0, 9.9995], [50.0, -50.0, 9.9995], [0.0, 50.0, 9.9995]]
        verts, faces = wall_and([close])
        assert not bool(run(verts, faces, u, v, z)[1].any())
        # 2 cm in front: hides everything
        verts, faces = wall_and([[[p[0], p[1], 9.98] for p in close]])
        assert bool(run(verts, faces, u, v, z)[1].all())
        # a plane between the camera and the near plane hides nothing; just beyond it, everything
        for depth, expected in ((0.04, False), (0.06, True)):
            tri = [[-1.0, -1.0, depth], [1.0, -1.0, depth], [0.0, 1.0, depth]]
            verts, faces = wall_and([tri])
            assert bool(run(verts, faces, u, v, z)[1].all()) is expected

    def test_own_surface_and_its_seams_hide_nothing(self):
        # a road seen at a grazing angle, cut into many triangles: no point hides behind its own plane
        road = primitives.grid((-2.0, 1.5, 2.0), (4.0, 0, 0), (0, 0, 200.0), 8, 64)
        verts = road.verts.double()
        faces = road.faces
        fragments = rasterize(verts, faces, CAM, near=NEAR)
        face = fragments.face_id[0]
        visible = face >= 0
        depth = fragments.depth[0]
        rx, ry = CAM.pixel_rays(torch.float64)
        # the road point of each pixel, moved within the road by 3 cm: it lands on another triangle
        # near a seam at some pixels
        z = torch.where(visible, depth, 1.0)
        x, y = rx[None, :] * z + 0.03, ry[:, None] * z
        z = z + 0.03
        u = CAM.fx * x / z + CAM.cx
        v = CAM.fy * y / z + CAM.cy
        candidates = visible & (u >= 0) & (u < CAM.width) & (v >= 0) & (v < CAM.height)
        args = (fragments, verts, faces, CAM, face, u, v, z, candidates, TOLERANCE)
        hidden = occluded(*args, near=NEAR)
        assert not bool(hidden.any())
        check_against_reference(args, hidden)


class TestMovingPoints:
    def test_wall_seen_moving_behind_thin_poles(self):
        """Points of a wall seen by a camera moving sideways pass behind poles narrower than a pixel."""
        wall = primitives.grid((10.0, 20.0, -10.0), (0, -40.0, 0), (0, 0, 20.0), 4, 4)
        poles = [primitives.box((5.0, -1.0 + 0.37 * k, 0.0), (0.01, 0.004, 3.0)) for k in range(6)]
        # a plate seen nearly edge-on: 1.5 m deep along the view, 2 mm thick, 2 cm beside the camera's axis
        plate = primitives.box((4.0, 0.02, 0.5), (1.5, 0.002, 0.8))
        objects = [SceneObject("wall", wall, 0)] + [
            SceneObject(f"pole{k}", pole, 1 + k, Static()) for k, pole in enumerate(poles)
        ]
        objects.append(SceneObject("plate", plate, len(objects), Static()))
        poses = [transforms.rigid(transforms.WORLD_R_CAMERA, (0.0, y, 0.2)) for y in (0.0, 0.05)]
        scene = Scene(tuple(objects), CameraRig(CAM, Keyframes([0.0, 0.1], poses)), num_frames=2, fps=10.0)
        out, captured = render_capturing(scene, 0, ("mask", "mask_backward"))
        for args, hidden in captured:
            surely, unsure = check_against_reference(args, hidden)
            assert surely > 30 and unsure == 0
        assert bool((out["mask"] == MASK_OCCLUDED).any())


def render_capturing(scene, frame, outputs, **options):
    """render_pair, with each call of the occlusion test and its result."""
    captured = []
    real = flow_module.occluded

    def capture(*args, **kwargs):
        captured.append((args, real(*args, **kwargs)))
        return captured[-1][1]

    flow_module.occluded = capture
    try:
        out = render_pair(scene, frame, outputs=outputs, **options)
    finally:
        flow_module.occluded = real
    return out, captured


class TestPaperPairs:
    @pytest.mark.parametrize(
        ("name", "frame"), [("complex-S4T4", 0), ("complex-S1T1", 3), ("complex-S2T3", 7), ("S4T1", 8)]
    )
    def test_small_pairs_against_every_face(self, name, frame):
        scene = paper_sequence(name, size=(48, 64))
        out, captured = render_capturing(scene, frame, ("mask", "mask_backward"))
        assert len(captured) == 2
        for (args, hidden), key in zip(captured, ("mask", "mask_backward"), strict=True):
            check_against_reference(args, hidden)
            # every valid pixel is truly visible, every truly hidden one is marked
            assert torch.equal(out[key] == MASK_OCCLUDED, hidden)
        assert any(bool(hidden.any()) for _, hidden in captured)

    def test_first_pair_of_complex_s4t4_at_full_size(self):
        """At 640×480 the test centred on pixel centres missed 30 of 255 hidden points (e.g. column 179,
        rows 266-274, behind the side of the oncoming car)."""
        scene = paper_sequence("complex-S4T4")
        start = time.perf_counter()
        out, captured = render_capturing(scene, 0, ("mask",))
        ((args, hidden),) = captured
        surely, unsure = check_against_reference(args, hidden)
        assert surely == 255 and unsure == 0
        assert bool(hidden[266:275, 179].all()) and int((out["mask"] == MASK_OCCLUDED).sum()) == 255
        assert not bool((out["mask"] == MASK_VALID)[266:275, 179].any())
        assert time.perf_counter() - start < 60


class TestRayTriangle:
    def test_matches_reference_in_both_dtypes(self):
        verts, faces = wall_and([sliver(40.2, 0.4, 10.0, 100.0, 5.0), sliver(70.0, 9.0, 5.0, 90.0, 3.0)])
        g = torch.Generator().manual_seed(5)
        n = 2000
        u = torch.rand(n, generator=g, dtype=torch.float64) * CAM.width
        v = torch.rand(n, generator=g, dtype=torch.float64) * CAM.height
        face = torch.randint(0, 3, (n,), generator=g)
        d64, in64 = ray_triangle(verts, faces, face, u, v, CAM)
        d32, in32 = ray_triangle(verts.float(), faces, face, u.float(), v.float(), CAM)
        expected = torch.tensor([10.0, 5.0, 3.0], dtype=torch.float64)[face]
        assert torch.allclose(d64, expected, rtol=1e-12)
        assert torch.allclose(d32.double(), expected, rtol=1e-3)  # the wall's corners are 1 km away
        assert bool(in64[face == 0].all())
        assert float((in64 != in32).float().mean()) < 0.01


def render_with_and_without_solids(scene, outputs=("mask", "mask_backward")):
    """render_pair, with each occlusion test's mask recomputed without `face_solid`: a list of
    (args, face_solid, mask with it, mask without it)."""
    calls = []
    real = flow_module.occluded

    def capture(*args, face_solid=None, **kwargs):
        hidden = real(*args, face_solid=face_solid, **kwargs)
        calls.append((args, face_solid, hidden, real(*args, **kwargs)))
        return hidden

    flow_module.occluded = capture
    try:
        render_pair(scene, 0, outputs=outputs)
    finally:
        flow_module.occluded = real
    return calls


def skipped_faces(args, face_solid):
    """`solid_back_faces` of the destination view of an occlusion test's arguments."""
    verts, faces = args[1], args[2]
    xyz = tuple(verts.detach()[:, k].double().contiguous() for k in range(3))
    return solid_back_faces(xyz, tuple(faces[:, k].contiguous() for k in range(3)), face_solid, NEAR)


def scene_of_boxes(boxes, camera_y=(0.0, 0.3)):
    """Closed boxes (solids) in front of a wall at x = 10 m, the camera looking along +x and moving
    sideways by `camera_y`."""
    wall = primitives.grid((10.0, 20.0, -10.0), (0, -40.0, 0), (0, 0, 20.0), 4, 4)
    objects = [SceneObject("wall", wall, 0)] + [
        SceneObject(f"box{k}", primitives.box(center, size), 1 + k, Static())
        for k, (center, size) in enumerate(boxes)
    ]
    poses = [transforms.rigid(transforms.WORLD_R_CAMERA, (0.0, y, 0.2)) for y in camera_y]
    return Scene(tuple(objects), CameraRig(CAM, Keyframes([0.0, 0.1], poses)), num_frames=2, fps=10.0)


class TestSolidBackFaces:
    def test_closed_boxes_give_the_same_mask_with_and_without_skipping(self):
        # boxes at several depths, two overlapping, one straddling the wall, one thin and seen edge-on
        scene = scene_of_boxes(
            [
                ((4.0, 0.3, 0.2), (0.6, 0.4, 1.0)),
                ((4.3, 0.5, 0.0), (0.5, 0.5, 0.5)),
                ((7.0, -0.8, -0.3), (1.0, 0.3, 0.8)),
                ((10.0, 1.2, 0.4), (1.0, 0.6, 0.6)),
                ((3.0, -0.3, 0.6), (1.5, 0.002, 0.3)),
            ]
        )
        calls = render_with_and_without_solids(scene)
        assert len(calls) == 2
        for args, face_solid, hidden, reference in calls:
            assert face_solid is not None and int(skipped_faces(args, face_solid).sum()) > 0
            assert torch.equal(hidden, reference)
            check_against_reference(args, hidden)
        assert all(bool(hidden.any()) for _, _, hidden, _ in calls)

    def test_nothing_of_a_box_around_the_camera_is_skipped(self):
        # The camera inside a room (a closed box): every face of it that the camera sees is a back face.
        # A box moving out through the room's far wall is hidden at the next frame by that back face
        # alone, so skipping it would call those points visible.
        room = ((0.0, 0.0, 0.2), (16.0, 16.0, 6.0))
        scene = scene_of_boxes([room, ((4.0, 0.3, 0.2), (0.6, 0.4, 1.0))])
        leaving = SceneObject(
            "leaving",
            primitives.box((0.0, 0.0, 0.0), (0.5, 1.0, 1.0)),
            len(scene.objects),
            Keyframes(
                [0.0, 0.1],
                [transforms.rigid(torch.eye(3, dtype=torch.float64), (x, -0.5, 0.3)) for x in (7.0, 9.0)],
            ),
        )
        scene = Scene((*scene.objects, leaving), scene.camera, num_frames=2, fps=10.0)
        calls = render_with_and_without_solids(scene, outputs=("mask",))
        ((args, face_solid, hidden, reference),) = calls
        skipped = skipped_faces(args, face_solid)
        room_faces = slice(32, 44)  # after the wall's 32
        assert bool((face_solid[room_faces] == face_solid[32]).all()) and int(face_solid[32]) >= 0
        assert not bool(skipped[room_faces].any())
        assert int(skipped.sum()) > 0  # the box in front of the camera still is skipped
        assert torch.equal(hidden, reference)
        check_against_reference(args, hidden)
        # every point of the leaving box is behind the far wall (without the wall's faces ~80 % are not)
        on_leaving = args[4] >= 44 + 12
        assert int(on_leaving.sum()) > 100 and bool(hidden[on_leaving].all())
