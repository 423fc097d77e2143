"""Back faces of solids (`rasterize(face_solid=...)`): skipping them never changes what is seen.

The claim (see `rasterize`): when no corner of a closed, outward-facing surface lies behind the near
plane, the camera is outside it and every ray reaching one of its back faces has first entered it
through a nearer front face, so the back faces can be dropped before any fragment is made. The tests
compare exactly against the rasteriser without `face_solid` on random closed boxes seen from anywhere
(outside, grazing, crossing the near plane, from inside), on the paper's street views, and in a batch;
and they show that the skipping happens, and only where the claim allows it.
"""

from __future__ import annotations

import math
import sys

import pytest
import torch

from torchflow import Intrinsics, rasterize
from torchflow.scene import primitives, transforms
from torchflow.scene.mesh import Mesh
from torchflow.scene.presets import paper_sequence

CAM = Intrinsics(fx=30.0, fy=30.0, cx=24.0, cy=20.0, width=48, height=40)
BACK = [[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 2.0]]  # clockwise in the image: a back face
NEAR = 0.05
coverage = sys.modules["torchflow.raster.coverage"]


def _assert_same(a, b):
    assert torch.equal(a.face_id, b.face_id)
    assert torch.equal(a.depth, b.depth) and torch.equal(a.bary, b.bary)


def _random_solids(seed: int) -> Mesh:
    """2-6 closed boxes and prisms, rotated, at random places around and in front of the camera."""
    gen = torch.Generator().manual_seed(seed)
    parts = []
    for _ in range(int(torch.randint(2, 7, (1,), generator=gen))):
        u = torch.rand(7, generator=gen, dtype=torch.float64)
        centre = ((u[0] - 0.5) * 6, (u[1] - 0.5) * 4, u[2] * 8 - 1)  # some around or behind the camera
        size = (0.2 + 3 * u[3], 0.2 + 3 * u[4], 0.2 + 3 * u[5])
        box = (
            primitives.box((0.0, 0.0, 0.0), size)
            if u[6] < 0.7
            else primitives.prism((0, 0, 0), size[0], size[1])
        )
        angles = (torch.rand(3, generator=gen) * 360).tolist()
        pose = transforms.rigid(transforms.rotation_zyx(*angles), torch.tensor(centre, dtype=torch.float64))
        parts.append(box.transformed(pose))
    return Mesh.concatenate(parts)


class TestSolids:
    @pytest.mark.parametrize("seed", range(40))
    def test_random_solids_look_the_same(self, seed):
        mesh = _random_solids(seed)
        verts = mesh.verts.to(torch.float32)
        assert mesh.num_solids >= 2
        plain = rasterize(verts, mesh.faces, CAM, near=NEAR)
        _assert_same(rasterize(verts, mesh.faces, CAM, near=NEAR, face_solid=mesh.face_solid), plain)

    def test_camera_inside_a_box_sees_its_inner_faces(self):
        mesh = primitives.box((0.3, -0.2, 0.5), (4.0, 3.0, 5.0))  # the camera at the origin is inside
        verts = mesh.verts.to(torch.float32)
        frags = rasterize(verts, mesh.faces, CAM, near=NEAR, face_solid=mesh.face_solid)
        assert bool(frags.covered.all())  # every pixel sees an inner (back) face
        _assert_same(frags, rasterize(verts, mesh.faces, CAM, near=NEAR))

    def test_back_faces_of_a_solid_in_front_of_the_near_plane_are_skipped(self):
        # A lone back face labelled as a solid breaks the contract on purpose: it shows the skipping.
        verts, faces = torch.tensor(BACK), torch.tensor([[0, 1, 2]])
        assert bool(rasterize(verts, faces, CAM).covered.any())
        assert not bool(rasterize(verts, faces, CAM, face_solid=torch.tensor([0])).covered.any())
        assert bool(rasterize(verts, faces, CAM, face_solid=torch.tensor([-1])).covered.any())

    def test_no_skipping_when_a_corner_of_the_solid_is_behind_the_near_plane(self):
        # The back face of solid 0 stays when another face of the same solid crosses the near plane,
        # and is skipped when that face belongs to another solid.
        crossing = [[5.0, 5.0, -1.0], [6.0, 5.0, 1.0], [5.0, 6.0, 1.0]]
        verts = torch.tensor(BACK + crossing)
        faces = torch.tensor([[0, 1, 2], [3, 4, 5]])
        same = rasterize(verts, faces, CAM, face_solid=torch.tensor([0, 0]))
        other = rasterize(verts, faces, CAM, face_solid=torch.tensor([0, 1]))
        assert bool((same.face_id == 0).any()) and not bool((other.face_id == 0).any())

    def test_batch_equals_each_view(self):
        mesh = _random_solids(3)
        near_view = mesh.verts.to(torch.float32) + torch.tensor([0.0, 0.0, -4.0])  # clips some solids
        views = torch.stack((mesh.verts.to(torch.float32), near_view))
        cams = [CAM, Intrinsics(fx=25.0, fy=35.0, cx=20.0, cy=22.0, width=48, height=40)]
        batch = rasterize(views, mesh.faces, cams, near=NEAR, face_solid=mesh.face_solid)
        for b in range(2):
            one = rasterize(views[b], mesh.faces, cams[b], near=NEAR, face_solid=mesh.face_solid)
            assert torch.equal(batch.face_id[b], one.face_id[0]) and torch.equal(batch.depth[b], one.depth[0])
            assert torch.equal(batch.bary[b], one.bary[0])
            _assert_same(one, rasterize(views[b], mesh.faces, cams[b], near=NEAR))

    @pytest.mark.parametrize(("name", "frame"), [("S1T1", 0), ("S4T2", 5), ("complex-S4T4", 8)])
    def test_street_views_look_the_same_with_fewer_fragments(self, name, frame, monkeypatch):
        scene = paper_sequence(name, size=(120, 160))
        geometry = scene.geometry
        cams = scene.camera_T_objects(frame)
        verts = geometry.to_camera(cams).to(torch.float32)
        counted = []
        scatter = coverage.scatter_fragments

        def counting(keys, pixel0, length, *args):
            counted[-1] += int(length.sum())
            return scatter(keys, pixel0, length, *args)

        monkeypatch.setattr(coverage, "scatter_fragments", counting)
        results = []
        for solids in (None, geometry.solids(cams)):
            counted.append(0)
            results.append(rasterize(verts, geometry.faces, scene.intrinsics, face_solid=solids))
        _assert_same(*results)
        assert counted[1] < 0.75 * counted[0]  # the buildings' far walls make ~40 % of the fragments

    def test_mirrored_objects_lose_their_solids(self):
        scene = paper_sequence("complex-S1T1", size=(24, 32))
        cams = scene.camera_T_objects(0)
        solids = scene.geometry.solids(cams)
        assert torch.equal(solids, scene.geometry.face_solid) and int(solids.max()) >= 0
        mirrored = cams.clone()
        mirrored[0, :, 0] *= -1  # the street (object slot 0) mirrored
        changed = scene.geometry.solids(mirrored)
        street = scene.geometry.face_slot == 0
        assert bool((changed[street] == -1).all())
        assert torch.equal(changed[~street], solids[~street])


def test_solid_ids_of_primitives_and_meshes():
    boxes = primitives.boxes(torch.zeros(3, 3), torch.ones(3, 3), [0, 1, 2])
    assert boxes.face_solid.tolist() == [k for k in range(3) for _ in range(12)]
    assert bool(
        (primitives.boxes(torch.zeros(2, 3), torch.ones(2, 3), [0, 1], bottom=False).face_solid == -1).all()
    )
    assert bool((primitives.prism((0, 0, 0), 1.0, 0.5).face_solid == 0).all())
    assert bool((primitives.grid((0, 0, 0), (1, 0, 0), (0, 1, 0), 2, 2).face_solid == -1).all())
    grid = primitives.grid((0, 0, 0), (1, 0, 0), (0, 1, 0), 1, 1)
    joined = Mesh.concatenate([boxes, grid, primitives.prism((0, 0, 0), 1.0, 0.5), grid])
    expected = [k for k in range(3) for _ in range(12)] + [-1, -1] + [3] * 32 + [-1, -1]
    assert joined.face_solid.tolist() == expected and joined.num_solids == 4
    turned = boxes.transformed(transforms.rigid(transforms.rotation_zyx(30, 10, 5), torch.zeros(3)))
    assert torch.equal(turned.face_solid, boxes.face_solid)
    mirror = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=torch.float64))
    assert bool((boxes.transformed(mirror).face_solid == -1).all())


@pytest.mark.parametrize(
    ("solid", "text"),
    [
        (torch.zeros(2, dtype=torch.int64), r"\(1,\)"),
        (torch.zeros(1), "integer"),
        (torch.tensor([-2]), ">= -1"),
    ],
)
def test_bad_mesh_face_solid(solid, text):
    with pytest.raises(ValueError, match=f"face_solid.*{text}"):
        Mesh(torch.tensor(BACK, dtype=torch.float64), torch.tensor([[0, 1, 2]]), face_solid=solid)


def test_a_solid_seen_edge_on_along_one_face_looks_the_same():
    """One face of the box lies in a plane through the camera centre (d = 0: it covers nothing)."""
    mesh = primitives.box((0.0, 0.0, 3.0), (2.0, 2.0, 2.0)).transformed(
        transforms.rigid(transforms.rotation_zyx(0.0, 0.0, 0.0), torch.tensor([1.0, 0.0, 0.0]))
    )  # the face at x = 0 contains the camera's optical axis plane x = 0
    verts = mesh.verts.to(torch.float64)
    _assert_same(
        rasterize(verts, mesh.faces, CAM, face_solid=mesh.face_solid), rasterize(verts, mesh.faces, CAM)
    )
    assert math.isfinite(float(rasterize(verts, mesh.faces, CAM).depth[0, 20, 30]))


def test_inside_out_and_flat_shapes_are_not_solids():
    """A box with a negative size is mirrored (its faces point inward) and a zero size is flat: neither
    bounds a solid, so nothing of them is skipped (found in review: an inside-out box lost its near
    faces)."""
    sizes = torch.tensor([[2.0, 1.5, -1.0], [2.0, 0.0, 1.0], [1.0, 1.0, 1.0]], dtype=torch.float64)
    centres = torch.tensor([[0.0, 0.0, 3.5], [3.0, 0.0, 6.0], [-3.0, 0.0, 6.0]], dtype=torch.float64)
    boxes = primitives.boxes(centres, sizes, [0, 1, 2])
    assert boxes.face_solid.tolist() == [-1] * 24 + [2] * 12
    assert bool((primitives.prism((0, 0, 4), 1.0, -0.5).face_solid == -1).all())
    verts = boxes.verts.to(torch.float32)
    _assert_same(
        rasterize(verts, boxes.faces, CAM, face_solid=boxes.face_solid), rasterize(verts, boxes.faces, CAM)
    )


@pytest.mark.parametrize("size", [(4.2, 1.8, 0.25), (4.2, 0.3, 1.5), (-1.0, 1.8, 1.5)])
def test_vehicle_too_small_for_its_wheels_raises(size):
    from torchflow.scene.urban import vehicle

    with pytest.raises(ValueError, match="vehicle needs"):
        vehicle(*size)
