"""Surface ids formed column by column: the ranks of torch.unique over rows, bit for bit."""

import torch

from torchflow.render.refine import row_ranks, surface_ids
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
