"""The camera-view model (`torchflow.view.FrameView`): object ids in its Fragments, its raster cache, and
results that do not depend on what any cache holds (`torchflow.caches.clear_caches`)."""

from __future__ import annotations

import dataclasses
import threading

import pytest
import torch

from torchflow.caches import clear_caches
from torchflow.errors import UserError
from torchflow.scene.presets import paper_sequence
from torchflow.truth import object_motions, point_flow, render_pair
from torchflow.view import FrameView, RasterCache

IDS = (40, 7, 23)  # object ids unlike the objects' slots 0, 1, 2


def renumbered(scene):
    """The scene with its objects' ids replaced by `IDS`."""
    objects = tuple(dataclasses.replace(o, object_id=i) for o, i in zip(scene.objects, IDS, strict=True))
    return dataclasses.replace(scene, objects=objects)


@pytest.fixture(scope="module")
def complex_scene():
    return paper_sequence("complex-S4T4", size=(60, 80))


class TestObjectIds:
    def test_view_fragments_hold_object_ids(self, complex_scene):
        scene = renumbered(complex_scene)
        view = FrameView.of(scene, 3)
        fragments = view.fragments()
        face_id, object_id = fragments.face_id[0], fragments.object_id[0]
        table = torch.cat((torch.tensor([-1]), scene.geometry.face_object))
        assert torch.equal(object_id, table[face_id + 1])
        assert set(object_id.unique().tolist()) == {-1, *IDS}  # sky and every object in view

    def test_object_slots_index_the_scene_s_objects(self, complex_scene):
        scene = renumbered(complex_scene)
        view = FrameView.of(scene, 3)
        slots, ids = view.object_slots(), view.fragments().object_id[0]
        assert set(slots.unique().tolist()) == {-1, 0, 1, 2}
        for slot, obj in enumerate(scene.objects):
            assert bool((ids[slots == slot] == obj.object_id).all())
        assert bool((ids[slots == -1] == -1).all())

    def test_flow_moves_each_object_by_its_slot_whatever_its_id(self, complex_scene):
        flows = []
        for scene in (complex_scene, renumbered(complex_scene)):
            views = [FrameView.of(scene, f) for f in (3, 4)]
            motion = object_motions(views[0].camera_T_objects, views[1].camera_T_objects, True)
            flow, _ = point_flow(views[0].fragments(), motion, scene.intrinsics, views[0].near,
                                 face_slot=views[0].face_slot)  # fmt: skip
            flows.append(flow)
        assert torch.equal(flows[0].isnan(), flows[1].isnan())
        assert torch.equal(flows[0].nan_to_num(), flows[1].nan_to_num())

    def test_several_motions_need_the_face_slots(self, complex_scene):
        view = FrameView.of(complex_scene, 3)
        motion = object_motions(view.camera_T_objects, view.camera_T_objects, True)
        with pytest.raises(UserError, match="face_slot"):
            point_flow(view.fragments(), motion, view.intrinsics, view.near)


class TestRasterCache:
    def test_fragments_are_kept_per_factor(self, complex_scene):
        view = FrameView.of(complex_scene, 0)
        assert isinstance(view.rasters, RasterCache) and 1 not in view.rasters
        first = view.fragments()
        assert 1 in view.rasters and 2 not in view.rasters
        assert view.fragments() is first and view.fragments(2) is not first

    def test_clearing_rasterises_again_to_the_same_bits(self, complex_scene):
        view = FrameView.of(complex_scene, 0)
        first = view.fragments()
        view.rasters.clear()
        again = view.fragments()
        assert again is not first
        for field in ("face_id", "object_id", "depth", "bary"):
            assert torch.equal(getattr(again, field), getattr(first, field))

    def test_a_replaced_view_has_a_cache_of_its_own(self, complex_scene):
        view = FrameView.of(complex_scene, 0)
        view.fragments()
        moved = dataclasses.replace(view, verts=FrameView.of(complex_scene, 5).verts)
        assert moved.rasters is not view.rasters and 1 not in moved.rasters
        assert not torch.equal(moved.fragments().depth, view.fragments().depth)

    def test_threads_asking_at_once_share_one_raster(self, complex_scene):
        view = FrameView.of(complex_scene, 0)
        seen, barrier = [], threading.Barrier(4)

        def ask():
            barrier.wait()
            seen.append(view.fragments(2))

        threads = [threading.Thread(target=ask) for _ in range(4)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        assert len(seen) == 4 and all(f is seen[0] for f in seen)

    def test_the_view_stays_frozen(self, complex_scene):
        view = FrameView.of(complex_scene, 0)
        with pytest.raises(dataclasses.FrozenInstanceError):
            view.rasters = RasterCache()


def test_clearing_every_cache_between_two_renders_changes_no_result():
    """Textures, atlases, mip pyramids, prefiltered textures, surfaces, siblings, topology and shading tables
    are all rebuilt after `clear_caches()`: a pair renders to the same bits, of the same scene and of the
    same scene built again (its procedural textures and meshes made anew)."""
    scene = paper_sequence("complex-S1T1", size=(36, 48))
    outputs = ("flow", "mask", "image1", "image2", "depth", "object_id", "flow_backward")
    first = render_pair(scene, 2, outputs=outputs)
    clear_caches()
    second = render_pair(scene, 2, outputs=outputs)
    clear_caches()
    rebuilt = paper_sequence("complex-S1T1", size=(36, 48))
    assert all(rebuilt.textures[m] is not t for m, t in scene.textures.items())  # the memo was emptied
    third = render_pair(rebuilt, 2, outputs=outputs)
    assert_same(first, second, outputs)
    assert_same(first, third, outputs)


def assert_same(first: dict, second: dict, outputs) -> None:
    for name in outputs:
        a, b = first[name], second[name]
        assert a.dtype == b.dtype and a.shape == b.shape
        same = torch.equal(a.nan_to_num(), b.nan_to_num()) if a.is_floating_point() else torch.equal(a, b)
        assert same, name
        if a.is_floating_point():
            assert torch.equal(a.isnan(), b.isnan()), name


def test_a_scaled_or_zero_rotation_is_refused_as_a_camera_pose():
    from torchflow.errors import UserError

    scene = paper_sequence("S1T1", size=(24, 32))
    for factor in (2.0, 0.0):
        pose = scene.camera_pose(0).clone()
        pose[:3, :3] *= factor
        with pytest.raises(UserError, match="camera_pose must be rigid"):
            FrameView.of(scene, 0, camera_pose=pose)
