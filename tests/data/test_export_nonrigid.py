"""The export writes `nonrigid` as a 0/1 PNG per pair, equal to `render_pair`'s map."""

from __future__ import annotations

from dataclasses import replace

import torch

from tests.truth.test_deforming import deforming_scene
from torchflow.data.export import export
from torchflow.io.png import read_png
from torchflow.truth import render_pair


def test_export_writes_the_nonrigid_map(tmp_path):
    scene = replace(deforming_scene(3), name="deforming")
    export(tmp_path, scenes=[scene], outputs=("nonrigid", "object_id"), progress=False)
    files = sorted(tmp_path.rglob("nonrigid/*.png"))
    assert len(files) == scene.num_frames - 1
    for k, path in enumerate(files):
        written = torch.from_numpy(read_png(path).astype("int64"))
        expected = render_pair(scene, k, outputs=("nonrigid",))["nonrigid"]
        assert bool(expected.any())
        assert torch.equal(written, expected.long())
