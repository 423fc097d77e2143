"""The street furniture of the random preset: RandomRanges.furniture."""

from __future__ import annotations

import pytest
import torch

from torchflow.errors import UserError
from torchflow.scene import builders, transforms
from torchflow.scene.classes import SemanticClass
from torchflow.scene.random_furniture import FURNITURE_KINDS, MAX_FURNITURE
from torchflow.scene.random_scenes import RandomRanges, random_pair
from torchflow.scene.trajectory import Static
from torchflow.scene.urban import StreetLayout
from torchflow.truth import render_pair

SIZE = (24, 32)
LAY = StreetLayout()


def _furniture(scene):
    return [o for o in scene.objects if o.name.split("-")[0] in FURNITURE_KINDS]


def _summary(scene):
    return [(o.name, o.object_id, o.trajectory, o.mesh.verts.shape) for o in _furniture(scene)]


def test_furniture_is_deterministic_per_seed_and_index_and_its_count_within_the_range():
    ranges = RandomRanges.classic(furniture=(3, 9))
    counts = set()
    for index in range(8):
        scene = random_pair(4, index, ranges, SIZE)[0]
        again = random_pair(4, index, ranges, SIZE)[0]
        assert _summary(scene) == _summary(again)
        items = _furniture(scene)
        counts.add(len(items))
        assert 3 <= len(items) <= 9
        ids = [o.object_id for o in scene.objects]
        assert len(set(ids)) == len(ids)
        vehicle_ids = [o.object_id for o in scene.objects[1:] if o.name.split("-")[0] not in FURNITURE_KINDS]
        assert all(o.object_id > max(vehicle_ids, default=0) for o in items)
        assert all(isinstance(o.trajectory, Static) for o in items)
    assert len(counts) > 1  # the count is drawn per pair
    other = [_summary(random_pair(5, index, ranges, SIZE)[0]) for index in range(8)]
    assert other != [_summary(random_pair(4, index, ranges, SIZE)[0]) for index in range(8)]


def test_every_kind_stands_on_a_sidewalk_facing_the_road():
    kinds = set()
    cross_lo, cross_hi = LAY.cross_x - LAY.cross_width / 2, LAY.cross_x + LAY.cross_width / 2
    for index in range(12):
        scene = random_pair(1, index, RandomRanges.classic(furniture=(MAX_FURNITURE, MAX_FURNITURE)), SIZE)[0]
        start_x = scene.camera.trajectory.start[0]
        for obj in _furniture(scene):
            kind = obj.name.split("-")[0]
            kinds.add(kind)
            verts = obj.mesh.verts @ transforms.rotation_zyx(obj.trajectory.yaw_deg, 0.0, 0.0).T
            verts = verts + torch.tensor(obj.trajectory.position, dtype=torch.float64)
            base = verts[obj.mesh.verts[:, 2] == 0]
            assert abs(verts[:, 2].min().item() - LAY.kerb_height) < 1e-6
            assert torch.all((base[:, 2] - LAY.kerb_height).abs() < 1e-6)
            # on a sidewalk, not on the road nor the cross road, in front of the buildings
            y = base[:, 1].abs()
            assert torch.all(y > LAY.half_road) and torch.all(y < LAY.half_road + LAY.sidewalk)
            assert torch.all(base[:, 1] * base[0, 1] > 0)  # one side only
            x = base[:, 0]
            assert torch.all((x < cross_lo) | (x > cross_hi)) and torch.all(x > -5.0)
            assert bool((x < cross_lo).all()) or bool((x > cross_hi).all())
            assert 8.0 <= obj.trajectory.position[0] - start_x <= 50.0  # ahead, in view
            side = 1.0 if obj.trajectory.position[1] > 0 else -1.0
            facing = transforms.rotation_zyx(obj.trajectory.yaw_deg, 0.0, 0.0)[:, 0]
            if kind == "fence":
                assert torch.allclose(facing, torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64))
            else:  # its +x looks across the road
                assert torch.allclose(
                    facing, torch.tensor([0.0, -side, 0.0], dtype=torch.float64), atol=1e-12
                )
    assert kinds == set(FURNITURE_KINDS)


def test_trees_and_signs_get_drawn_seeds():
    trees, signs = set(), set()
    for index in range(10):
        for obj in _furniture(random_pair(2, index, RandomRanges.classic(furniture=(12, 12)), SIZE)[0]):
            if obj.name.startswith("tree"):
                trees.add(tuple(obj.mesh.verts.flatten().tolist()))
            if obj.name.startswith("traffic_sign"):
                signs.add(len(obj.mesh.verts))  # the plate's shape sets its corner count
    assert len(trees) > 1 and len(signs) > 1
    assert len(builders.tree(seed=0).verts) * 3 == len(next(iter(trees)))


def test_the_class_map_shows_furniture():
    found = set()
    for index in range(3):
        scene, frame, _ = random_pair(0, index, RandomRanges.classic(furniture=(8, 8)), (48, 64))
        ids = render_pair(scene, frame, outputs=("class_id",), supersample=1)["class_id"]
        found |= set(torch.unique(ids).tolist())
    furniture = {SemanticClass.POLE, SemanticClass.VEGETATION, SemanticClass.TRAFFIC_SIGN,
                 SemanticClass.TRAFFIC_LIGHT, SemanticClass.FENCE}  # fmt: skip
    assert len(found & {int(c) for c in furniture}) >= 3
    plain = set()
    for index in range(3):
        scene, frame, _ = random_pair(0, index, RandomRanges.classic(), (48, 64))
        ids = render_pair(scene, frame, outputs=("class_id",), supersample=1)["class_id"]
        plain |= set(torch.unique(ids).tolist())
    assert not plain & {int(c) for c in furniture}


def test_furniture_leaves_the_other_draws_as_they_were():
    for ranges in (
        RandomRanges.classic(vehicles=(6, 6)),
        RandomRanges.classic(vehicles=(0, 6), vehicle_colours=True),
    ):
        on = RandomRanges.classic(**{**ranges.__dict__, "furniture": (4, 10)})
        for index in range(5):
            plain, frame, meta = random_pair(3, index, ranges, SIZE)
            with_furniture, frame_on, meta_on = random_pair(3, index, on, SIZE)
            assert (frame_on, meta_on) == (frame, meta)
            assert with_furniture.camera.trajectory == plain.camera.trajectory
            n = len(plain.objects)
            assert [(o.name, o.object_id, o.trajectory) for o in with_furniture.objects[:n]] == [
                (o.name, o.object_id, o.trajectory) for o in plain.objects
            ]
            assert len(with_furniture.objects) >= n + 4


@pytest.mark.parametrize("value", [(0, MAX_FURNITURE + 1), (-1, 2), (3, 2), (0.0, 2.0), (1,), 3])
def test_a_bad_furniture_range_names_it(value):
    with pytest.raises(UserError, match="furniture"):
        RandomRanges.classic(furniture=value)


def test_a_camera_beyond_the_street_still_gets_its_furniture_on_the_sidewalks():
    scene = random_pair(0, 0, RandomRanges.classic(start_x=(400.0, 400.0), furniture=(10, 10)), SIZE)[0]
    items = _furniture(scene)
    assert len(items) == 10
    for obj in items:
        x, y, z = obj.trajectory.position
        assert -5.0 < x < LAY.length - 5.0 and LAY.half_road < abs(y) < LAY.half_road + LAY.sidewalk
        assert abs(z - LAY.kerb_height) < 1e-6
