"""`torchflow bench raster --scene FILE`: the rasteriser timed on a frame of a scene file."""

from pathlib import Path

import pytest

from torchflow.errors import UserError
from torchflow.raster import rasterize
from torchflow.scene import load_scene
from torchflow.tools.bench_raster import bench_raster, raster_case
from torchflow.view import FrameView

CRATE = Path(__file__).resolve().parents[2] / "scenes" / "crate.toml"


def test_a_scene_files_frame_is_what_is_timed():
    row = raster_case(1, 1, "cpu", False, (24, 32), scene_file=str(CRATE), frame=1)
    scene = load_scene(CRATE)
    scene = scene.with_intrinsics(scene.intrinsics.scaled((24, 32)))
    view = FrameView.of(scene, 1)
    assert row["triangles"] == view.faces.shape[0] and row["size"] == [24, 32]
    covered = rasterize(view.verts, view.faces, view.intrinsics, face_object=view.face_slot).covered
    assert row["covered_fraction"] == float(covered.float().mean())
    assert row["torchflow_ms"] > 0 and "open3d_ms" not in row


def test_bad_scene_arguments():
    with pytest.raises(FileNotFoundError, match="absent.toml"):
        bench_raster([], 1, "cpu", scene="absent.toml")
    with pytest.raises(UserError, match="frame must be an int >= 0"):
        bench_raster([], 1, "cpu", scene=str(CRATE), frame=-1)
