"""Rigid parts moving on their object (`torchflow.scene.parts`): spins and nesting against closed forms,
wheels rolling without slipping (the contact point at rest in the world, by finite differences of
`Scene.world_triangles`), steering against a circular path's curvature, the odometry's closed forms
against an independent integration, the solids rule, bad input, metadata and scene-file keys."""

from __future__ import annotations

import math

import pytest
import torch

from torchflow.camera import Intrinsics
from torchflow.errors import UserError
from torchflow.scene import CameraRig, Scene, SceneFileError, SceneObject, load_scene, transforms
from torchflow.scene.odometry import Odometer
from torchflow.scene.parts import Part, PartMotion, Rolling, Spin
from torchflow.scene.primitives import box, boxes, prism
from torchflow.scene.trajectory import CameraAxes, ConstantVelocity, Keyframes, Static
from torchflow.truth import render_pair

CAM = Intrinsics(fx=40.0, fy=40.0, cx=32.0, cy=24.0, width=64, height=48)


def rot_z(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)


def rot_y(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=torch.float64)


def two_boxes():
    """Box 0 (the body, vertices 0..23) and box 1 (vertices 24..47), each a closed solid."""
    return boxes([(0.0, 0.0, 0.5), (0.0, 0.0, 2.0)], [(1.0, 1.0, 1.0), (0.5, 0.5, 0.5)], [0, 0])


def scene_of(mesh, trajectory, motion, frames: int = 4, fps: float = 1.0) -> Scene:
    obj = SceneObject("thing", mesh, 1, trajectory, deformation=motion)
    return Scene((obj,), CameraRig(CAM, CameraAxes(Static((-10.0, 0.0, 1.0)))), num_frames=frames, fps=fps)


class TestSpin:
    def test_a_point_turns_about_the_axis_by_rate_times_t(self):
        mesh = two_boxes()
        centre = torch.tensor([0.0, 0.0, 2.0], dtype=torch.float64)
        motion = PartMotion([Part("top", torch.arange(24, 48), Spin((0.0, 0.0, 2.0), 30.0, centre))])
        rest = mesh.verts
        for t in (0.0, 0.7, 2.5, -1.25):
            moved = motion.verts(t, rest)
            expected = (rest[24:] - centre) @ rot_z(math.radians(30.0 * t)).T + centre
            torch.testing.assert_close(moved[24:], expected, rtol=0, atol=1e-12)
            assert torch.equal(moved[:24], rest[:24])  # the body stays

    def test_world_triangles_place_the_spinning_part(self):
        mesh = two_boxes()
        motion = PartMotion([Part("top", torch.arange(24, 48), Spin((0.0, 0.0, 1.0), 90.0, (0.0, 0.0, 2.0)))])
        scene = scene_of(mesh, Static((5.0, 1.0, 0.0), yaw_deg=90.0), motion)
        verts, faces, _ = scene.world_triangles(1)
        rest = mesh.verts[24:] - torch.tensor([0.0, 0.0, 2.0], dtype=torch.float64)
        in_object = rest @ rot_z(math.pi / 2).T + torch.tensor([0.0, 0.0, 2.0], dtype=torch.float64)
        expected = in_object @ rot_z(math.pi / 2).T + torch.tensor([5.0, 1.0, 0.0], dtype=torch.float64)
        torch.testing.assert_close(verts[24:], expected, rtol=0, atol=1e-12)
        assert torch.equal(faces, scene.world_triangles(0)[1])

    def test_a_child_rides_on_its_parent(self):
        mesh = boxes([(0.0, 0.0, 0.5), (1.0, 0.0, 0.5), (1.0, 0.5, 0.5)], [(0.2, 0.2, 0.2)] * 3, [0, 0, 0])
        steer = Spin((0.0, 0.0, 1.0), 10.0, (1.0, 0.0, 0.5))
        spin = Spin((0.0, 1.0, 0.0), 100.0, (1.0, 0.5, 0.5))
        motion = PartMotion(
            [
                Part("knuckle", torch.arange(24, 48), steer),
                Part("wheel", torch.arange(48, 72), spin, "knuckle"),
            ]
        )
        t = 0.8
        poses = motion.part_poses(t)
        torch.testing.assert_close(poses[1], steer.pose(t) @ spin.pose(t), rtol=0, atol=0)
        moved = motion.verts(t, mesh.verts)
        expected = transforms.apply(steer.pose(t), transforms.apply(spin.pose(t), mesh.verts[48:]))
        torch.testing.assert_close(moved[48:], expected, rtol=0, atol=1e-12)


class TestRolling:
    def test_the_contact_point_is_at_rest_in_the_world(self):
        radius, speed, yaw = 0.3, 2 * math.pi * 0.3, 30.0  # one turn a second
        wheel = prism((0.0, 0.0, radius), radius, 0.2, 12)  # vertex 9 (at 270°) is the lowest
        heading = torch.tensor(
            [math.cos(math.radians(yaw)), math.sin(math.radians(yaw)), 0.0], dtype=torch.float64
        )
        path = ConstantVelocity((1.0, 2.0, 0.0), tuple((speed * heading).tolist()), yaw)
        motion = PartMotion(
            [Part("wheel", torch.arange(wheel.verts.shape[0]), Rolling(path, radius, (0, 0, radius)))]
        )
        scene = scene_of(wheel, path, motion)
        h = 1e-4
        for frame in (0, 1, 2):  # the wheel has turned a whole number of times: vertex 9 is down again
            before, after = scene.world_triangles(frame - h)[0], scene.world_triangles(frame + h)[0]
            velocity = (after - before) / (2 * h)
            assert float(scene.world_triangles(frame)[0][9, 2]) == pytest.approx(0.0, abs=1e-12)
            assert float(velocity[9].norm()) < 1e-6  # the contact point
            torch.testing.assert_close(velocity[24], speed * heading, rtol=0, atol=1e-6)  # the hub
            top = velocity[3]  # at 90°, the top
            torch.testing.assert_close(top, 2 * speed * heading, rtol=0, atol=1e-6)

    def test_spin_angle_is_distance_over_radius(self):
        path = ConstantVelocity((0.0, 0.0, 0.0), (-3.0, 0.0, 0.0), 180.0)  # forward along its own +x
        wheel = Rolling(path, 0.5, (1.0, 0.8, 0.5))
        assert wheel.spin_angle(2.0) == pytest.approx(12.0, abs=1e-12)
        pose = wheel.pose(2.0)
        torch.testing.assert_close(pose[:3, :3], rot_y(12.0), rtol=0, atol=1e-12)
        torch.testing.assert_close(
            pose[:3, :3] @ wheel.centre + pose[:3, 3], wheel.centre, rtol=0, atol=1e-12
        )
        reverse = Rolling(ConstantVelocity((0.0, 0.0, 0.0), (3.0, 0.0, 0.0), 180.0), 0.5, (0, 0, 0.5))
        assert reverse.spin_angle(2.0) == pytest.approx(-12.0, abs=1e-12)

    def test_a_parked_wheel_stays(self):
        wheel = Rolling(Static((3.0, 4.0, 0.0), yaw_deg=20.0), 0.3, (0.0, 0.0, 0.3), wheelbase=2.5)
        assert torch.equal(wheel.pose(7.5), torch.eye(4, dtype=torch.float64))


def circle(radius: float, speed: float, seconds: float, step: float) -> Keyframes:
    """A left turn on a circle about (0, radius): keys every `step` seconds, heading along the tangent."""
    w = speed / radius
    times = [k * step for k in range(round(seconds / step) + 1)]
    poses = [
        transforms.rigid(rot_z(w * t), (radius * math.sin(w * t), radius - radius * math.cos(w * t), 0.0))
        for t in times
    ]
    return Keyframes(times, poses)


class TestOdometry:
    def test_keyframe_distance_matches_an_independent_integration(self):
        path = circle(8.0, 4.0, 3.0, 0.25)
        t = torch.linspace(0.0, 2.3, 46001, dtype=torch.float64)
        poses = torch.stack([path.pose(float(x)) for x in t[::50]])  # 921 poses, one every 2.5 ms
        step = poses[1:, :3, 3] - poses[:-1, :3, 3]
        heading = (poses[1:, :3, 0] + poses[:-1, :3, 0]) / 2  # trapezoid of x̂·dp
        reference = float((step * heading).sum())
        assert Odometer(path).distance(2.3) == pytest.approx(reference, abs=2e-5)
        assert Odometer(path).distance(9.0) == Odometer(path).distance(3.0)  # held after the last key

    def test_the_numerical_path_agrees_with_the_closed_forms(self):
        path = circle(8.0, 4.0, 3.0, 0.25)

        class Smooth:  # the same circle, not a Keyframes: the quadrature's case
            def pose(self, t):
                w = 4.0 / 8.0
                return transforms.rigid(
                    rot_z(w * t), (8.0 * math.sin(w * t), 8.0 - 8.0 * math.cos(w * t), 0.0)
                )

        odometer = Odometer(Smooth())
        assert odometer.distance(2.3) == pytest.approx(4.0 * 2.3, abs=1e-7)  # the arc length v·t
        speed, yaw_rate = odometer.motion(1.1)
        assert speed == pytest.approx(4.0, abs=1e-6) and yaw_rate == pytest.approx(0.5, abs=1e-6)
        assert odometer.distance(-1.0) == pytest.approx(-4.0, abs=1e-7)
        assert Odometer(path).curvature(1.1) == pytest.approx(1 / 8.0, rel=2e-3)  # chords of a 16-gon

    def test_steering_follows_the_curvature(self):
        radius, wheelbase = 8.0, 2.6
        path = circle(radius, 4.0, 3.0, 0.02)
        front = Rolling(path, 0.3, (1.3, 0.8, 0.3), wheelbase=wheelbase)
        expected = math.atan(wheelbase / radius)
        assert front.steering_angle(1.234) == pytest.approx(expected, abs=1e-5)
        axle = front.pose(1.234)[:3, 1]  # the wheel's axle, +y of the object at rest
        assert math.atan2(-float(axle[0]), float(axle[1])) == pytest.approx(expected, abs=1e-5)
        right = Rolling(circle(-radius, 4.0, 3.0, 0.02), 0.3, (1.3, 0.8, 0.3), wheelbase=wheelbase)
        assert right.steering_angle(1.234) == pytest.approx(-expected, abs=1e-5)
        assert Rolling(path, 0.3, (1.3, 0.8, 0.3)).steering_angle(1.234) == 0.0


class TestSolidsAndRigidity:
    def test_a_whole_part_keeps_its_solid_a_split_one_opens(self):
        mesh = two_boxes()
        spin = Spin((0.0, 0.0, 1.0), 45.0, (0.0, 0.0, 2.0))
        whole = PartMotion([Part("top", torch.arange(24, 48), spin)])
        assert torch.equal(whole.face_solid(mesh.faces, mesh.face_solid), mesh.face_solid)
        assert bool(whole.face_rigid(mesh.faces).all())
        split = PartMotion([Part("half", torch.arange(24, 36), spin)])
        solid = split.face_solid(mesh.faces, mesh.face_solid)
        assert bool((solid[:12] == 0).all()) and bool((solid[12:] == -1).all())
        rigid = split.face_rigid(mesh.faces)
        in_part = (mesh.faces >= 24) & (mesh.faces < 36)
        assert torch.equal(rigid, in_part.all(1) | ~in_part.any(1))
        scene = scene_of(mesh, Static(), whole)
        assert torch.equal(scene.geometry.face_solid, mesh.face_solid)
        assert not bool(scene.geometry.face_nonrigid.any())


class TestBadInput:
    @pytest.mark.parametrize(
        "parts, match",
        [
            ([Part("a", torch.arange(3), Spin((0, 0, 1), 1.0)), Part("b", torch.arange(2, 5), Static())],
             r"parts\[1\] \('b'\): verts share vertex 2 with part 'a'"),
            ([Part("a", torch.tensor([1, 1]), Static())], "repeat a vertex"),
            ([Part("a", torch.tensor([-1]), Static())], ">= 0"),
            ([Part("a", torch.zeros(0, dtype=torch.int64), Static())], "non-empty 1-D integer"),
            ([Part("a", torch.tensor([0.5]), Static())], "integer"),
            ([Part("a", torch.arange(2), Static(), parent="b")], "parent 'b' is not the name of an earlier"),
            ([Part("a", torch.arange(2), Static()), Part("a", torch.arange(2, 4), Static())], "name already"),
            ([Part("a", torch.arange(2), "spin")], "motion must have a pose"),
            ([], "non-empty sequence of Part"),
        ],
    )  # fmt: skip
    def test_bad_parts_are_refused(self, parts, match):
        with pytest.raises(UserError, match=match):
            PartMotion(parts)

    def test_indices_beyond_the_mesh_name_the_object(self):
        motion = PartMotion([Part("lid", torch.arange(20, 30), Static())])
        with pytest.raises(UserError, match="'crate': deformation: part 'lid' verts index vertex 29"):
            SceneObject("crate", box((0, 0, 0), (1, 1, 1)), 1, deformation=motion)

    @pytest.mark.parametrize(
        "make, match",
        [
            (lambda: Spin((0, 0, 0), 1.0), "axis must not be zero"),
            (lambda: Spin((0, 0, 1), float("nan")), "rate_deg_s must be a finite"),
            (lambda: Rolling(Static(), 0.0, (0, 0, 0)), "radius must be > 0"),
            (lambda: Rolling(Static(), 0.3, (0, 0)), "centre must be three"),
            (lambda: Rolling(Static(), 0.3, (0, 0, 0), wheelbase=-1.0), "wheelbase must be None or > 0"),
        ],
    )
    def test_bad_motions_are_refused(self, make, match):
        with pytest.raises(UserError, match=match):
            make()


def test_object_metadata_lists_the_parts_with_their_poses():
    mesh = two_boxes()
    spin = Spin((0.0, 0.0, 1.0), 45.0, (0.0, 0.0, 2.0))
    scene = scene_of(mesh, Static((6.0, 0.0, 0.0)), PartMotion([Part("top", torch.arange(24, 48), spin)]))
    objects = render_pair(scene, 1, outputs=("objects",))["objects"]
    assert objects["part_name"] == ["top"] and objects["part_object"].tolist() == [0]
    expected = torch.stack((spin.pose(1.0), spin.pose(2.0)))[None]
    torch.testing.assert_close(objects["object_T_part"], expected, rtol=0, atol=0)


SCENE = """
[scene]
num_frames = 3
fps = 2.0
[camera]
width = 64
height = 48
focal_mm = 35
sensor_width_mm = 36
[camera.trajectory]
type = "static"
position = [-8, 0, 1.5]
[[objects]]
name = "cart"
id = 1
[objects.trajectory]
type = "constant_velocity"
start = [0, 0, 0]
velocity = [2, 0, 0]
[[objects.parts]]
kind = "box"
center = [0, 0, 0.8]
size = [2, 1, 0.6]
[[objects.parts]]
kind = "prism"
center = [0.7, 0.6, 0.3]
radius = 0.3
width = 0.2
name = "front"
wheel = true
steer = true
[[objects.parts]]
kind = "box"
center = [0, 0, 1.5]
size = [0.4, 0.4, 0.4]
name = "turret"
spin_axis = [0, 0, 2]
spin_rate_deg_s = 90
spin_centre = [0, 0, 1.5]
[[objects.parts]]
kind = "box"
center = [0, 0, 2]
size = [0.2, 0.2, 0.2]
parent = "turret"
[objects.parts.keyframes]
times = [0, 1]
positions = [[0, 0, 0], [0, 0, 1]]
"""


class TestSceneFiles:
    def test_part_motions_are_read(self, tmp_path):
        path = tmp_path / "cart.toml"
        path.write_text(SCENE)
        motion = load_scene(path).objects[0].deformation
        assert motion.names == ["front", "turret", "part-3"]
        poses = motion.part_poses(0.5)
        wheel = Rolling(ConstantVelocity((0, 0, 0), (2, 0, 0)), 0.3, (0.7, 0.6, 0.3), wheelbase=1.4)
        torch.testing.assert_close(poses[0], wheel.pose(0.5), rtol=0, atol=1e-12)
        torch.testing.assert_close(poses[1], Spin((0, 0, 1), 90.0, (0, 0, 1.5)).pose(0.5), rtol=0, atol=1e-12)
        lift = transforms.rigid(torch.eye(3, dtype=torch.float64), (0.0, 0.0, 0.5))
        torch.testing.assert_close(poses[2], poses[1] @ lift, rtol=0, atol=1e-12)

    @pytest.mark.parametrize(
        "old, new, match",
        [
            (
                "spin_rate_deg_s = 90",
                "spin_rate = 90",
                r"objects\[0\]\.parts\[2\]\.spin_rate_deg_s: missing key",
            ),
            (
                "wheel = true\nsteer = true",
                "steer = true",
                r"objects\[0\]\.parts\[1\]\.steer: expected a moving",
            ),
            ('parent = "turret"', 'parent = "turet"', r"objects\[0\]\.parts\[3\]\.parent: expected the name"),
            (
                "wheel = true",
                "wheel = true\nspin_axis = [0, 1, 0]",
                r"parts\[1\]\.wheel: expected one motion",
            ),
            ("spin_axis = [0, 0, 2]", "spin_axis = [0, 0, 0]", r"parts\[2\]\.spin_axis"),
            ("wheel = true", "wheel = true\nwheel_size = 2", r"parts\[1\]\.wheel_size: unknown key"),
            ("times = [0, 1]", "times = [1, 0]", r"parts\[3\]\.keyframes\.times"),
        ],
    )
    def test_errors_name_the_file_object_part_and_key(self, tmp_path, old, new, match):
        assert old in SCENE
        path = tmp_path / "bad.toml"
        path.write_text(SCENE.replace(old, new))
        with pytest.raises(SceneFileError, match=match) as error:
            load_scene(path)
        assert "bad.toml" in str(error.value)
