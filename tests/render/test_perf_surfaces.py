"""Surface ids formed column by column: the ranks of torch.unique over rows, bit for bit."""

import torch

from torchflow.render.refine import SURFACE_QUANTUM, row_ranks, surface_ids
from torchflow.scene.presets import paper_sequence


def test_row_ranks_are_unique_over_rows():
    generator = torch.Generator().manual_seed(3)
    key = torch.randint(-2, 3, (500, 6), generator=generator).to(torch.float64)
    key[::7] = key[1::7][: key[::7].shape[0]]  # repeated rows
    flip = (key == 0) & (torch.rand(key.shape, generator=generator) < 0.5)
    key = torch.where(flip, -key, key)  # -0.0 beside 0.0: equal, as unique compares them
    assert bool(torch.signbit(key[key == 0]).any())
    expected = torch.unique(key, dim=0, return_inverse=True)[1]
    assert torch.equal(row_ranks(key), expected)
    assert torch.equal(row_ranks(key[:1]), torch.zeros(1, dtype=torch.int64))


def test_surface_ids_are_dense_ranks():
    ids = surface_ids(paper_sequence("S1T1", size=(48, 64)).geometry)
    assert torch.equal(ids.unique(), torch.arange(int(ids.max()) + 1))


def test_surface_ids_match_one_pinv_over_all_faces():
    """The shapes' pseudo-inverses computed once each give the ids of the key built with one pinv over
    every face (the key written out here as surface_ids describes it)."""
    geometry = paper_sequence("complex-S4T4", size=(48, 64)).geometry
    faces, verts, uv = geometry.faces, geometry.verts, geometry.uv
    p0, p1, p2 = (verts.index_select(0, faces[:, k]) for k in range(3))
    normal = torch.linalg.cross(p1 - p0, p2 - p0)
    normal = normal / normal.norm(dim=1, keepdim=True).clamp(min=1e-300)
    second = torch.where(normal[:, 1].abs() > 1e-9, normal[:, 1], normal[:, 2])
    lead = torch.where(normal[:, 0].abs() > 1e-9, normal[:, 0], second)
    normal = normal * torch.where(lead < 0, -1.0, 1.0)[:, None]
    t0, t1, t2 = (uv.index_select(0, faces[:, k]) for k in range(3))
    gradient = torch.stack((t1 - t0, t2 - t0), 2) @ torch.linalg.pinv(torch.stack((p1 - p0, p2 - p0), 2))
    constant = t0 - (gradient @ p0[:, :, None])[:, :, 0]
    plane = torch.cat((normal, (normal * p0).sum(1)[:, None], gradient.flatten(1), constant), 1)
    key = torch.cat((torch.stack((geometry.face_slot, geometry.face_material), 1).to(torch.float64),
                     torch.round(plane / SURFACE_QUANTUM)), 1)  # fmt: skip
    if geometry.face_part is not None:
        key = torch.cat((key, geometry.face_part.to(torch.float64)[:, None]), 1)
    assert geometry.face_nonrigid is None
    assert torch.equal(surface_ids(geometry), torch.unique(key, dim=0, return_inverse=True)[1])
