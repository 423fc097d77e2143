"""The people of the random preset: RandomRanges.pedestrians and RandomRanges.cyclists."""

from __future__ import annotations

import pytest
import torch

from torchflow.errors import UserError
from torchflow.scene.classes import SemanticClass as C
from torchflow.scene.random_people import CYCLIST_SPEEDS, PEDESTRIAN_SPEEDS, PEOPLE_VIEW
from torchflow.scene.random_scenes import RandomRanges, random_pair
from torchflow.scene.skinning import Skin
from torchflow.scene.urban import StreetLayout

SIZE = (24, 32)
LAY = StreetLayout()


def people(scene):
    return [o for o in scene.objects if o.name.split("-")[0] in ("pedestrian", "cyclist")]


def summary(scene):
    return [(o.name, o.object_id, o.trajectory, o.deformation.offset_s) for o in people(scene)]


def test_off_in_classic_and_other_draws_unchanged():
    plain = random_pair(
        3, 2, RandomRanges.classic(building_seed=(0, 0), vehicles=(2, 2), furniture=(2, 2)), SIZE
    )[0]
    crowded = random_pair(
        3,
        2,
        RandomRanges.classic(building_seed=(0, 0), vehicles=(2, 2), furniture=(2, 2), pedestrians=(4, 4)),
        SIZE,
    )[0]
    assert not people(plain) and not plain.deforming
    assert len(people(crowded)) == 4 and crowded.deforming
    # every other object (street, vehicles, furniture) is as it was, ids included
    assert [(o.name, o.object_id, o.trajectory) for o in crowded.objects if o not in people(crowded)] == [
        (o.name, o.object_id, o.trajectory) for o in plain.objects
    ]
    assert crowded.camera == plain.camera


def test_deterministic_counts_in_range_and_placed_on_the_street():
    ranges = RandomRanges.classic(building_seed=(0, 0), pedestrians=(1, 4), cyclists=(0, 2))
    counts, kinds = set(), set()
    for index in range(5):
        scene = random_pair(7, index, ranges, SIZE)[0]
        assert summary(scene) == summary(random_pair(7, index, ranges, SIZE)[0])
        walkers = [o for o in people(scene) if o.name.startswith("pedestrian")]
        riders = [o for o in people(scene) if o.name.startswith("cyclist")]
        assert 1 <= len(walkers) <= 4 and 0 <= len(riders) <= 2
        counts.add((len(walkers), len(riders)))
        camera_x = scene.camera.trajectory.start[0]
        ids = [o.object_id for o in scene.objects]
        assert len(set(ids)) == len(ids)
        for obj in people(scene):
            assert isinstance(obj.deformation, Skin)
            (x, y, z), velocity = obj.trajectory.start, torch.tensor(obj.trajectory.velocity)
            speed = float(velocity.norm())
            if obj in walkers:
                assert PEDESTRIAN_SPEEDS[0] <= speed <= PEDESTRIAN_SPEEDS[1]
                assert set(obj.mesh.face_class.tolist()) == {int(C.PERSON)}
                if z == 0.0:  # crossing the road ahead of the camera
                    assert abs(y) < LAY.half_road and abs(float(velocity[0])) < 1e-9
                    kinds.add("crossing")
                else:  # on a sidewalk, along it, beside the cross road
                    assert z == LAY.kerb_height and LAY.half_road < abs(y) < LAY.half_road + LAY.sidewalk
                    assert abs(x - LAY.cross_x) > LAY.cross_width / 2 and abs(float(velocity[1])) < 1e-9
                    kinds.add("sidewalk")
                assert camera_x + PEOPLE_VIEW[0] <= x <= camera_x + PEOPLE_VIEW[1] + LAY.cross_width + 2
            else:
                assert CYCLIST_SPEEDS[0] <= speed <= CYCLIST_SPEEDS[1] and z == 0.0
                assert set(obj.mesh.face_class.tolist()) == {int(C.RIDER), int(C.BICYCLE)}
                # keeping right: the velocity's right-hand side points away from the road's centre
                right = torch.tensor([float(velocity[1]), -float(velocity[0])])
                centre = (
                    torch.tensor([LAY.cross_x - x, -y])
                    if abs(x - LAY.cross_x) < 3
                    else torch.tensor([0.0, -y])
                )
                assert float(right @ centre) < 0
    assert len(counts) > 1 and kinds == {"crossing", "sidewalk"}
    assert summary(random_pair(8, 0, ranges, SIZE)[0]) != summary(random_pair(7, 0, ranges, SIZE)[0])


def test_cyclists_draws_do_not_depend_on_the_pedestrians():
    one = random_pair(2, 5, RandomRanges.classic(building_seed=(0, 0), cyclists=(2, 2)), SIZE)[0]
    both = random_pair(
        2, 5, RandomRanges.classic(building_seed=(0, 0), cyclists=(2, 2), pedestrians=(3, 3)), SIZE
    )[0]
    riders = [[(o.trajectory, o.deformation.offset_s) for o in people(s) if o.name.startswith("cyclist")]
              for s in (one, both)]  # fmt: skip
    assert riders[0] == riders[1]


@pytest.mark.parametrize("value", [(0, 13), (2, 1), (0.0, 1.0), (-1, 2)])
def test_bad_ranges(value):
    with pytest.raises(UserError, match="pedestrians"):
        RandomRanges.classic(pedestrians=value)
