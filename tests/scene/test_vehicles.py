"""Vehicle builders (`torchflow.scene.builders.vehicles`) and the random preset's vehicles
(`torchflow.scene.random_vehicles`): documented sizes and classes, closed solids, determinism by seed,
wheels that roll on the vehicle's path, the classes in a rendered class map, and the preset's draws."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from torchflow.camera import Intrinsics
from torchflow.errors import UserError
from torchflow.scene import CameraRig, Scene, SceneFileError, load_scene, transforms
from torchflow.scene.builders.vehicles import (
    PROPORTIONS,
    VEHICLE_CLASSES,
    VEHICLE_KINDS,
    build_vehicle,
    bus,
    car,
    truck,
    van,
)
from torchflow.scene.classes import SemanticClass as C
from torchflow.scene.parts import PartMotion
from torchflow.scene.random_scenes import RandomRanges, random_pair
from torchflow.scene.random_vehicles import MAX_PARKED, parked_vehicles
from torchflow.scene.textures import default_textures
from torchflow.scene.trajectory import CameraAxes, ConstantVelocity, Static
from torchflow.scene.urban import StreetLayout
from torchflow.truth import render_pair

TRIANGLES = {"car": 356, "van": 368, "bus": 356, "truck": 368}  # from the docstrings


def welded_edges(mesh, solid: int) -> torch.Tensor:
    faces = mesh.faces[mesh.face_solid == solid]
    _, welded = torch.unique(mesh.verts, dim=0, return_inverse=True)
    f = welded[faces]
    return torch.cat((f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]))


def signed_volume(mesh, solid: int) -> float:
    v = mesh.verts[mesh.faces[mesh.face_solid == solid]]
    return float((v[:, 0] * torch.linalg.cross(v[:, 1], v[:, 2])).sum() / 6)


@pytest.mark.parametrize("kind", VEHICLE_KINDS)
@pytest.mark.parametrize("seed", [0, 7])
def test_sizes_classes_and_wheels_as_documented(kind, seed):
    vehicle = build_vehicle(kind, seed)
    mesh = vehicle.mesh
    length, width, height = vehicle.size
    ranges = PROPORTIONS[kind]
    for value, key in ((length, "length"), (width, "width"), (height, "height")):
        low, high = ranges[key]
        assert low - 1e-9 <= value <= high + 1e-9, key
    assert ranges["wheel_radius"][0] <= vehicle.wheel_radius <= ranges["wheel_radius"][1]
    assert mesh.num_faces == TRIANGLES[kind]
    assert set(mesh.face_class.tolist()) == {int(VEHICLE_CLASSES[kind])}
    low, high = mesh.verts.amin(0), mesh.verts.amax(0)
    assert float(low[2]) == pytest.approx(0.0, abs=1e-12)  # the wheels stand on the ground
    torch.testing.assert_close((low + high)[:2], torch.zeros(2, dtype=torch.float64), rtol=0, atol=1e-12)
    for verts, centre in zip(vehicle.wheel_verts, vehicle.wheel_centres, strict=True):
        offsets = mesh.verts[verts] - centre
        assert float(offsets[:, [0, 2]].norm(dim=1).max()) == pytest.approx(vehicle.wheel_radius, abs=1e-12)
    front, rear = vehicle.wheel_centres[0, 0], vehicle.wheel_centres[2, 0]
    assert float(front - rear) == pytest.approx(vehicle.wheelbase)


@pytest.mark.parametrize("make", [car, van, bus, truck])
def test_every_part_is_a_closed_outward_solid(make):
    mesh = make(3).mesh
    assert int(mesh.face_solid.min()) >= 0
    for solid in range(mesh.num_solids):
        edges = welded_edges(mesh, solid)
        forward = {tuple(e) for e in edges.tolist()}
        assert all((b, a) in forward for a, b in forward), solid  # every edge met once each way
        assert signed_volume(mesh, solid) > 0


def test_deterministic_by_seed():
    for kind in VEHICLE_KINDS:
        a, b, c = build_vehicle(kind, 5), build_vehicle(kind, 5), build_vehicle(kind, 6)
        assert torch.equal(a.mesh.verts, b.mesh.verts) and torch.equal(
            a.mesh.face_material, b.mesh.face_material
        )
        assert not torch.equal(a.mesh.verts, c.mesh.verts)
    with pytest.raises(UserError, match="kind must be one of"):
        build_vehicle("tram")
    with pytest.raises(UserError, match="seed"):
        car(-1)


def test_wheels_roll_and_the_front_ones_steer():
    vehicle = car(2)
    path = ConstantVelocity((0.0, 0.0, 0.0), (5.0, 0.0, 0.0))
    obj = vehicle.scene_object("car", 1, path)
    motion = obj.deformation
    assert isinstance(motion, PartMotion)
    assert motion.names == ["wheel_front_left", "wheel_front_right", "wheel_rear_left", "wheel_rear_right"]
    assert [p.motion.wheelbase for p in motion.parts] == [vehicle.wheelbase] * 2 + [None] * 2
    t = 0.4
    for pose, centre in zip(motion.part_poses(t), vehicle.wheel_centres, strict=True):
        angle = 5.0 * t / vehicle.wheel_radius
        c, s = math.cos(angle), math.sin(angle)
        expected = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=torch.float64)
        torch.testing.assert_close(pose[:3, :3], expected, rtol=0, atol=1e-12)  # straight: no steering
        torch.testing.assert_close(transforms.apply(pose, centre[None])[0], centre, rtol=0, atol=1e-12)
    assert vehicle.scene_object("parked", 2, Static((1.0, 2.0, 0.0))).deformation is None


def test_classes_show_in_a_rendered_class_map():
    objects = (
        car(1).scene_object("car", 1, ConstantVelocity((8.0, 2.5, 0.0), (-3.0, 0.0, 0.0), 180.0)),
        bus(1).scene_object("bus", 2, Static((16.0, -3.5, 0.0))),
        truck(1).scene_object("truck", 3, ConstantVelocity((14.0, 5.5, 0.0), (2.0, 0.0, 0.0))),
    )
    camera = CameraRig(Intrinsics(fx=30.0, fy=30.0, cx=40.0, cy=30.0, width=80, height=60),
                       CameraAxes(Static((0.0, 0.0, 1.5))))  # fmt: skip
    scene = Scene(objects, camera, num_frames=2, textures=default_textures(1))
    class_id = render_pair(scene, 0, outputs=("class_id",))["class_id"]
    assert {int(C.CAR), int(C.BUS), int(C.TRUCK), int(C.SKY)} <= set(class_id.unique().tolist())


class TestRandomPreset:
    KINDS = RandomRanges.classic(vehicles=(6, 6), vehicle_kinds=("van", "bus"))

    def test_off_in_classic_and_the_other_draws_stay(self):
        default, _, _ = random_pair(4, 2, RandomRanges.classic(vehicles=(6, 6)), (48, 64))
        built, frame, _ = random_pair(4, 2, self.KINDS, (48, 64))
        assert random_pair(4, 2, RandomRanges.classic(vehicles=(6, 6)), (48, 64))[1] == frame
        assert [o.name for o in default.objects] == [o.name for o in built.objects]
        assert default.objects[1].deformation is None  # today's low-poly car
        for a, b in zip(default.objects[1:], built.objects[1:], strict=True):
            assert a.trajectory == b.trajectory and a.object_id == b.object_id
            assert isinstance(b.deformation, PartMotion)
            kind = b.mesh.face_class[0]
            assert int(kind) in (int(C.CAR), int(C.BUS))  # a van is a car
        assert torch.equal(default.camera_pose(frame), built.camera_pose(frame))

    def test_deterministic_per_seed_and_index(self):
        ranges = replace(self.KINDS, parked=(4, 8))
        a, b = random_pair(9, 3, ranges, (48, 64))[0], random_pair(9, 3, ranges, (48, 64))[0]
        assert [o.name for o in a.objects] == [o.name for o in b.objects]
        assert all(torch.equal(x.mesh.verts, y.mesh.verts) for x, y in zip(a.objects, b.objects, strict=True))
        other = random_pair(9, 4, ranges, (48, 64))[0]
        assert [o.name for o in other.objects] != [o.name for o in a.objects] or not all(
            torch.equal(x.mesh.verts, y.mesh.verts) for x, y in zip(a.objects, other.objects, strict=False)
        )
        ids = [o.object_id for o in a.objects]
        assert len(set(ids)) == len(ids)

    def test_parked_vehicles_stand_on_the_sidewalks_in_rows(self):
        lay = StreetLayout()
        parked = parked_vehicles(1, 0, (MAX_PARKED, MAX_PARKED), 10.0, 50)
        assert len(parked) >= 8 and [o.object_id for o in parked] == list(range(50, 50 + len(parked)))
        spans = {1.0: [], -1.0: []}
        cross = (lay.cross_x - lay.cross_width / 2, lay.cross_x + lay.cross_width / 2)
        for obj in parked:
            assert obj.deformation is None and not obj.trajectory.moving
            pose = obj.trajectory.pose(0.0)
            corners = transforms.apply(pose, obj.mesh.verts)
            low, high = corners.amin(0), corners.amax(0)
            side = 1.0 if float(pose[1, 3]) > 0 else -1.0
            assert float(low[2]) == pytest.approx(lay.kerb_height, abs=1e-9)
            inner = float(low[1]) if side > 0 else -float(high[1])
            outer = float(high[1]) if side > 0 else -float(low[1])
            assert (
                inner == pytest.approx(lay.half_road + 0.3, abs=1e-6) and outer < lay.half_road + lay.sidewalk
            )
            assert float(high[0]) <= cross[0] or float(low[0]) >= cross[1]  # clear of the cross road
            assert float(low[0]) >= 10.0
            spans[side].append((float(low[0]), float(high[0])))
            heading = float(pose[0, 0])  # nose along that side's traffic
            assert heading == pytest.approx(1.0 if side < 0 else -1.0)
        for row in spans.values():
            row.sort()
            assert all(b[0] - a[1] >= 1.0 - 1e-9 for a, b in zip(row, row[1:], strict=False))

    @pytest.mark.parametrize(
        "changes, match",
        [
            ({"vehicle_kinds": ("car", "tram")}, "RandomRanges.vehicle_kinds must be None or a non-empty"),
            ({"vehicle_kinds": ()}, "RandomRanges.vehicle_kinds"),
            ({"vehicle_kinds": "car"}, "RandomRanges.vehicle_kinds"),
            ({"parked": (2, 1)}, "RandomRanges.parked must be a tuple"),
            ({"parked": (0, MAX_PARKED + 1)}, "RandomRanges.parked"),
            ({"parked": (0.0, 2.0)}, "RandomRanges.parked"),
        ],
    )
    def test_bad_ranges_name_the_field(self, changes, match):
        with pytest.raises(UserError, match=match):
            RandomRanges.classic(**changes)


HEADER = """
[scene]
num_frames = 3
[camera]
width = 64
height = 48
focal_mm = 35
sensor_width_mm = 36
[camera.trajectory]
type = "static"
position = [-12, 0, 1.5]
"""
TRUCK = """
[[objects]]
name = "lorry"
id = 1
kind = "truck"
seed = 2
translation = [0, 0, 0.2]
[objects.trajectory]
type = "constant_velocity"
start = [0, 3, 0]
velocity = [0, 4, 0]
yaw_deg = 90
"""


class TestSceneFiles:
    def test_a_vehicle_kind_rolls_on_its_trajectory(self, tmp_path):
        path = tmp_path / "truck.toml"
        path.write_text(HEADER + TRUCK)
        obj = load_scene(path).objects[0]
        vehicle = truck(2)
        offset = torch.tensor([0.0, 0.0, 0.2], dtype=torch.float64)
        assert torch.equal(obj.mesh.verts, vehicle.mesh.verts + offset)
        assert set(obj.mesh.face_class.tolist()) == {int(C.TRUCK)}
        motion = obj.deformation
        assert motion.names == ["lorry.wheel_front_left", "lorry.wheel_front_right", "lorry.wheel_rear_left",
                                "lorry.wheel_rear_right"]  # fmt: skip
        angle = 4.0 * 0.7 / vehicle.wheel_radius  # straight ahead at 4 m/s along its own +x
        c, s = math.cos(angle), math.sin(angle)
        spin = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=torch.float64)
        for pose, centre in zip(motion.part_poses(0.7), vehicle.wheel_centres + offset, strict=True):
            torch.testing.assert_close(pose[:3, :3], spin, rtol=0, atol=1e-12)
            torch.testing.assert_close(transforms.apply(pose, centre[None])[0], centre, rtol=0, atol=1e-12)

    @pytest.mark.parametrize(
        "extra, match",
        [
            ("rotation_deg = [10, 0, 0]", r"objects\[0\]\.rotation_deg: expected no such key on a vehicle"),
            ("spin_axis = [0, 1, 0]", r"objects\[0\]\.spin_axis: expected no such key on a vehicle"),
            ('class = "car"', r"objects\[0\]\.class: unknown key"),
            ("seed = -1", r"objects\[0\]\.seed"),
        ],
    )
    def test_bad_keys_name_the_object_and_key(self, tmp_path, extra, match):
        path = tmp_path / "bad.toml"
        text = TRUCK.replace("seed = 2\n", "") if extra.startswith("seed") else TRUCK
        path.write_text(HEADER + text.replace('kind = "truck"', f'kind = "truck"\n{extra}'))
        with pytest.raises(SceneFileError, match=match):
            load_scene(path)
