"""Ground truth on rigid parts moving on their object (a bus's rolling, steering wheels) and on skinned
riders and walkers, against the float64 ray-traced reference of tests/truth/test_deforming.py
(`reference_pair`: the scene's public triangles placed in each camera, rasterised in float64, the same
barycentrics carried to t + k, visibility by the every-face ray test); the wheels' kinematics from the
rendered scene flow alone; surfaces of different parts apart for adaptive supersampling; the wheels of a
random pair's vehicles on a curved street steering with the curve.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tests.raster.reference import rasterize_reference
from tests.truth.test_deforming import (
    BASELINE,
    CAM,
    EDGE_PX,
    FPS,
    NEAR,
    assert_flow_matches,
    camera_triangles,
    project,
    reference_pair,
    visibility,
)
from torchflow import render_tracks
from torchflow.render.refine import surface_ids
from torchflow.render.supersample import refined_pixels
from torchflow.scene import primitives, transforms
from torchflow.scene.builders.cyclists import BIKE_JOINTS, cyclist
from torchflow.scene.builders.people import pedestrian
from torchflow.scene.builders.vehicles import WHEEL_NAMES, Vehicle, bus
from torchflow.scene.classes import SemanticClass
from torchflow.scene.materials import Material
from torchflow.scene.mesh import Mesh
from torchflow.scene.parts import Part, PartMotion, Rolling, Spin
from torchflow.scene.paths import Arc, CentreLine, LanePath, Line
from torchflow.scene.random_roads import RoadRanges, draw_road, on_layout
from torchflow.scene.random_vehicles import with_kinds
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.trajectory import CameraAxes, ConstantVelocity, Keyframes, OnboardCamera, Static
from torchflow.truth import MASK_OCCLUDED, MASK_VALID, render_pair
from torchflow.view import FrameView

SPEED = 8.0  # the bus's, m/s
ARC_RADIUS = 20.0
ARC_FROM = 0.25  # seconds: the bus drives a straight line until then, then the arc (turning left)
FRONT_LEFT = WHEEL_NAMES.index("wheel_front_left")
HUB_HALF = 7.6 / 12.0  # metres: the flush square's edges 7.6 px from the image centre, 0.4 px into a pixel


def ground() -> SceneObject:
    return SceneObject(
        "ground", primitives.grid((-5.0, -20.0, 0.0), (40.0, 0.0, 0.0), (0.0, 40.0, 0.0), 4, 4), 0
    )


def bus_scene(fps: float = FPS, num_frames: int = 6) -> tuple[Scene, Vehicle]:
    """A bus crossing 4.75 m before a camera that creeps forward, its left side (and front left wheel) to
    the camera: a straight line for `ARC_FROM` s, then an arc of `ARC_RADIUS` turning left, keyed every
    50 ms (`Keyframes`: the wheels' odometry has closed forms on it)."""
    built = bus(3)
    line = CentreLine([Line(6.0), Arc(ARC_RADIUS, 30.0), Line(20.0)], (5.0, -9.3), 90.0)
    lane = LanePath(line, SPEED, 6.0 - SPEED * ARC_FROM)
    times = [-0.1 + 0.05 * k for k in range(17)]
    path = Keyframes(times, [lane.pose(t) for t in times])
    camera = CameraAxes(ConstantVelocity((-1.0, 0.0, 1.0), (0.5, 0.0, 0.0)))
    objects = (ground(), built.scene_object("bus", 1, path))
    return Scene(objects, CameraRig(CAM, camera, baseline=BASELINE), num_frames=num_frames, fps=fps), built


@pytest.fixture(scope="module")
def buses():
    return bus_scene()


def wheel_pixels(scene: Scene, face_id: torch.Tensor, part: int = FRONT_LEFT) -> torch.Tensor:
    """(H, W) bool: the pixels whose face belongs to part `part` of the bus (slot 1)."""
    geometry = scene.geometry
    inside = face_id >= 0
    face = face_id.clamp(min=0)
    return inside & (geometry.face_slot[face] == 1) & (geometry.face_part[face] == part)


class TestWheelsAgainstReference:
    def test_forward_flow_mask_scene_flow_depth_and_nonrigid(self, buses):
        scene, built = buses
        frame = 4  # on the arc: the front wheels steer
        outputs = ("flow", "mask", "scene_flow", "depth_next", "nonrigid", "face_id")
        pair = render_pair(scene, frame, outputs=outputs)
        reference = reference_pair(scene, frame, frame + 1)
        valid = assert_flow_matches(pair["flow"], pair["mask"], reference, 2e-3)
        kept = torch.from_numpy(reference["kept"])
        assert torch.equal(pair["face_id"][kept], torch.from_numpy(reference["face_id"])[kept])
        scene_error = (pair["scene_flow"].double() - torch.from_numpy(reference["scene_flow"])).abs()
        assert float(scene_error.amax(0)[valid].max()) < 1e-4
        later = rasterize_reference(*camera_triangles(scene, frame + 1), CAM, near=NEAR)
        sure = torch.from_numpy((later.edge_margin > EDGE_PX) & (later.face_id >= 0))
        torch.testing.assert_close(pair["depth_next"][sure].double(), torch.from_numpy(later.depth)[sure],
                                   atol=1e-4, rtol=1e-5)  # fmt: skip
        # a rigid part is rigid: no pixel is non-rigid, as the reference's lookup of face_nonrigid says
        face_nonrigid = scene.geometry.face_nonrigid.numpy()
        looked_up = np.where(reference["face_id"] >= 0, face_nonrigid[reference["face_id"].clip(0)], False)
        assert not looked_up.any() and not bool(pair["nonrigid"].any())
        # the wheel is seen, steering, and its flow is not the body's rigid flow
        wheel = wheel_pixels(scene, pair["face_id"]) & valid
        assert int(wheel.sum()) > 40
        axle = scene.objects[1].deformation.part_poses(scene.time(frame))[
            FRONT_LEFT, :3, 1
        ]  # Rz(δ) Ry(θ) e_y
        steer = math.atan2(-float(axle[0]), float(axle[1]))
        assert math.isclose(steer, math.atan(built.wheelbase / ARC_RADIUS), rel_tol=1e-3)  # chords of the arc
        rows, cols = reference["pixels"]
        point = reference["point"][wheel[rows, cols].numpy()]
        before, after = (
            transforms.inverse(scene.camera_pose(f)) @ scene.object_poses(f)[1] for f in (frame, frame + 1)
        )
        carried = transforms.apply(after @ transforms.inverse(before), torch.from_numpy(point)).numpy()
        rigid = np.stack(project(carried)) - np.stack(project(point))  # the wheel bolted to the body
        assert np.abs(pair["flow"][:, wheel].double().numpy() - rigid).max() > 2.0

    def test_backward_flow_and_scene_flow(self, buses):
        scene, _ = buses
        pair = render_pair(scene, 3, outputs=("flow_backward", "mask_backward", "scene_flow_backward"))
        reference = reference_pair(scene, 4, 3)
        valid = assert_flow_matches(
            pair["flow_backward"], pair["mask_backward"], reference, 2e-3, (MASK_VALID, MASK_OCCLUDED)
        )
        expected = torch.from_numpy(reference["scene_flow"])
        assert float((pair["scene_flow_backward"].double() - expected).abs().amax(0)[valid].max()) < 1e-4
        assert int((valid & wheel_pixels(scene, torch.from_numpy(reference["face_id"]))).sum()) > 40

    def test_the_ground_contact_point_rests(self):
        """From the rendered scene flow and the camera's motion alone: the world velocity of the wheel's
        pixels (central differences over ±1 ms) is a rigid field whose value at the point under the
        wheel's centre on the road is zero, and whose spin is speed / radius."""
        fps = 1000.0
        scene, built = bus_scene(fps, num_frames=202)
        frame = 100  # t = 0.1 s, on the straight line
        ahead = render_pair(scene, frame, outputs=("points", "scene_flow", "face_id"), dtype=torch.float64)
        behind = render_pair(scene, frame - 1, outputs=("scene_flow_backward",), dtype=torch.float64)
        wheel = wheel_pixels(scene, ahead["face_id"])
        wheel &= torch.isfinite(ahead["scene_flow"][0]) & torch.isfinite(behind["scene_flow_backward"][0])
        assert int(wheel.sum()) > 40

        def world(f, camera_points):
            return transforms.apply(scene.camera_pose(f), camera_points)

        point = ahead["points"][:, wheel].T
        later = world(frame + 1, point + ahead["scene_flow"][:, wheel].T)
        earlier = world(frame - 1, point + behind["scene_flow_backward"][:, wheel].T)
        velocity = (later - earlier) * (fps / 2)
        position = world(frame, point)
        # V(p) = a + Ω × p = a - [p]× Ω, least squares over the wheel's pixels
        n = position.shape[0]
        skew = torch.zeros(n, 3, 3, dtype=torch.float64)
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -position[:, 2], position[:, 1], -position[:, 0]
        skew = skew - skew.transpose(1, 2)
        system = torch.cat((torch.eye(3, dtype=torch.float64).expand(n, 3, 3), -skew), 2).reshape(3 * n, 6)
        a, omega = torch.linalg.lstsq(system, velocity.reshape(-1, 1)).solution.view(2, 3)
        assert float((system @ torch.cat((a, omega))[:, None] - velocity.reshape(-1, 1)).abs().max()) < 1e-3
        world_T_bus = scene.object_poses(frame)[1]
        centre = transforms.apply(world_T_bus, built.wheel_centres[FRONT_LEFT][None])[0]
        contact = centre - torch.tensor([0.0, 0.0, built.wheel_radius], dtype=torch.float64)
        assert float((a + torch.linalg.cross(omega, contact)).norm()) < 1e-3 * SPEED
        hub = a + torch.linalg.cross(omega, centre)
        torch.testing.assert_close(hub, SPEED * world_T_bus[:3, 0], atol=1e-3, rtol=0)
        axle = world_T_bus[:3, 1]  # rolling forward turns the wheel about the bus's +y
        torch.testing.assert_close(omega, SPEED / built.wheel_radius * axle, atol=1e-3, rtol=0)

    def test_a_track_on_the_tyre_goes_round(self, buses):
        """Points tracked on the front left tyre over a whole turn of the wheel, against the reference's
        projection and visibility of the same barycentrics; about the wheel's centre, in its steered frame,
        each turns by the rolled angle."""
        scene, built = buses
        start = 1
        verts, faces = camera_triangles(scene, start)
        raster = rasterize_reference(verts, faces, CAM, near=NEAR)
        face_id = torch.from_numpy(raster.face_id)
        material = scene.geometry.face_material[face_id.clamp(min=0)]
        tyre = wheel_pixels(scene, face_id) & (material == Material.TYRE)
        tyre &= torch.from_numpy(raster.edge_margin > 0.05)
        rows, cols = (index.numpy()[::4] for index in tyre.nonzero(as_tuple=True))
        assert len(rows) >= 3
        frames = np.linspace(start, 5.4, 7).tolist()
        queries = torch.tensor(np.stack((np.full(len(rows), start), cols + 0.5, rows + 0.5), 1))
        out = render_tracks(scene, queries, frames)
        face, bary = raster.face_id[rows, cols], raster.bary[rows, cols]
        rolling = scene.objects[1].deformation.parts[FRONT_LEFT].motion
        angles, rolled = [], []
        for t, frame in enumerate(frames):
            verts, _ = camera_triangles(scene, frame)
            point = np.einsum("nk,nkc->nc", bary, verts[faces[face]])
            codes, sure = visibility(point, face, verts, faces)
            u, v = project(point)
            expected = torch.from_numpy(np.stack((u, v), 1))
            torch.testing.assert_close(out["tracks"][:, t].double(), expected, atol=2e-3, rtol=1e-6)
            sure = torch.from_numpy(sure)
            assert torch.equal(out["visible"][sure, t], torch.from_numpy(codes == MASK_VALID)[sure])
            # Rz(-δ) (p - c) = Ry(θ) (p_rest - c): the angle atan2(x, z) about the axle grows by θ
            seconds = scene.time(frame)
            camera_T_bus = transforms.inverse(scene.camera_pose(frame)) @ scene.object_poses(frame)[1]
            local = transforms.apply(transforms.inverse(camera_T_bus), out["points"][:, t].double())
            unsteered = (local - built.wheel_centres[FRONT_LEFT]) @ transforms.rotation_zyx(
                math.degrees(rolling.steering_angle(seconds))
            )
            angles.append(torch.atan2(unsteered[:, 0], unsteered[:, 2]).numpy())
            rolled.append(rolling.spin_angle(seconds))
        turned = np.unwrap(np.stack(angles), axis=0)
        turned -= turned[0]
        rolled = np.array(rolled) - rolled[0]
        assert rolled[-1] > 2 * math.pi  # a whole turn
        np.testing.assert_allclose(turned, np.repeat(rolled[:, None], len(rows), 1), atol=2e-3)
        assert bool(out["visible"].all(0).any()) and not bool(out["visible"].all())


def people_scene() -> Scene:
    """A cyclist riding across before a still camera and a pedestrian walking the other way."""
    rider = cyclist("cyclist", 1, (4.0, -1.8, 0.0), 90.0, 5.0, seed=2)
    walker = pedestrian("walker", 2, (3.5, 0.9, 0.0), -90.0, 1.4, seed=5)
    camera = CameraAxes(Static((0.0, 0.0, 1.0)))
    return Scene((ground(), rider, walker), CameraRig(CAM, camera, baseline=BASELINE), num_frames=4, fps=FPS)


def shape_changes(obj: SceneObject, times) -> torch.Tensor:
    """(F,) bool: the faces of `obj` whose edge lengths change at any of `times` (a triangle that keeps
    them moves rigidly; one that does not deforms), from the deformed vertices alone."""
    rest, faces = obj.mesh.verts, obj.mesh.faces

    def edges(verts):
        p = verts[faces]  # F×3×3
        return (p - p.roll(1, dims=1)).norm(dim=2)

    lengths = edges(rest)
    change = torch.stack([(edges(obj.deformation.verts(t, rest)) - lengths).abs().amax(1) for t in times])
    return change.amax(0) > 1e-9


class TestPeopleAgainstReference:
    def test_flow_mask_and_nonrigid(self):
        scene = people_scene()
        frame = 1
        pair = render_pair(scene, frame, outputs=("flow", "mask", "nonrigid", "face_id"))
        reference = reference_pair(scene, frame, frame + 1)
        assert_flow_matches(pair["flow"], pair["mask"], reference, 2e-3, (MASK_VALID, MASK_OCCLUDED))
        kept = torch.from_numpy(reference["kept"])
        geometry = scene.geometry
        # every face whose shape changes is non-rigid; the bicycle's faces all keep theirs
        times = [scene.time(f) for f in np.linspace(0.0, 3.0, 13)]
        bounds = geometry.face_slot.bincount().cumsum(0).tolist()
        for slot in (1, 2):
            changes = shape_changes(scene.objects[slot], times)
            flagged = geometry.face_nonrigid[bounds[slot - 1] : bounds[slot]]
            assert bool(changes.any()) and not bool((changes & ~flagged).any())
        bicycle = geometry.face_class == SemanticClass.BICYCLE
        assert bool(bicycle.any()) and not bool(geometry.face_nonrigid[bicycle].any())
        # the output is the reference's lookup of face_nonrigid at its visible face, pixel for pixel
        face = torch.from_numpy(reference["face_id"])
        looked_up = (face >= 0) & geometry.face_nonrigid[face.clamp(min=0)]
        assert torch.equal(pair["nonrigid"][kept], looked_up[kept])
        seen = kept & (face >= 0)
        on_bicycle = seen & bicycle[face.clamp(min=0)]
        for slot in (1, 2):  # both bodies show non-rigid pixels; the bicycle rigid ones
            assert int((seen & looked_up & (geometry.face_slot[face.clamp(min=0)] == slot)).sum()) > 10
        assert int(on_bicycle.sum()) > 5 and not bool(pair["nonrigid"][on_bicycle].any())


class TestPartsAreSurfacesApart:
    """`Deformation.face_part` keeps the faces of different rigid parts on different surfaces."""

    @staticmethod
    def plate_and_disc(deforming: bool) -> Scene:
        """A vertical plate 5 m ahead with a square hole, and in the hole a square of the same plane and
        the same uv mapping (a hub flush with its body) that turns a quarter turn a frame about its
        centre (or, rigid, does not move)."""
        outer = torch.tensor(
            [[5.0, y, z] for y, z in ((2, 0), (-2, 0), (-2, 2.4), (2, 2.4))], dtype=torch.float64
        )
        h = HUB_HALF
        inner = torch.tensor([[5.0, y, 1.2 + z] for y, z in ((h, -h), (-h, -h), (-h, h), (h, h))],
                             dtype=torch.float64)  # fmt: skip
        verts = torch.cat((outer, inner, inner))
        ring = [[0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]]
        faces = torch.tensor(ring + [[8, 9, 10], [8, 10, 11]])
        uv = torch.stack((-verts[:, 1], verts[:, 2]), 1)
        mesh = Mesh(verts, faces, uv, Material.KERB)
        disc = Part("disc", torch.arange(8, 12), Spin((1.0, 0.0, 0.0), 90.0 * FPS, (5.0, 0.0, 1.2)))
        plate = SceneObject("plate", mesh, 1, deformation=PartMotion([disc]) if deforming else None)
        rig = CameraRig(CAM, CameraAxes(Static((0.0, 0.0, 1.2))))
        return Scene((plate,), rig, num_frames=2, fps=FPS)

    def test_coplanar_faces_of_two_parts_get_two_surfaces(self):
        rigid, spinning = (surface_ids(self.plate_and_disc(d).geometry) for d in (False, True))
        assert len(set(rigid.tolist())) == 1  # one plane, one material, one uv mapping: one surface
        assert set(spinning[:8].tolist()).isdisjoint(spinning[8:].tolist())
        assert len(set(spinning[:8].tolist())) == 1 and len(set(spinning[8:].tolist())) == 1

    def test_a_turning_hub_is_refined_along_its_edge(self):
        """The pixels whose footprint the square's edge crosses (the square turned a quarter turn: the
        same outline, its texture turned) are refined at k = 2; flush and rigid, none of them is."""
        # the edge's columns and rows (y = ±h, z = 1.2 ± h at x = 5 seen from (0, 0, 1.2)), where it
        # passes between the subsamples of k = 2 (at 0.25 and 0.75 of a pixel)
        low, high = (math.floor(CAM.cx - CAM.fx * y / 5.0) for y in (HUB_HALF, -HUB_HALF))
        top, bottom = (math.floor(CAM.cy - CAM.fy * dz / 5.0) for dz in (HUB_HALF, -HUB_HALF))
        edge = torch.zeros(CAM.height, CAM.width, dtype=torch.bool)
        edge[top + 1 : bottom, [low, high]] = True
        edge[[top, bottom], low + 1 : high] = True
        for deforming in (False, True):
            refined = refined_pixels(FrameView.of(self.plate_and_disc(deforming), 1), 2)
            assert bool(refined[edge].all()) if deforming else not bool(refined[edge].any())

    def test_skin_face_parts_are_the_joints_of_its_rigid_faces(self):
        rider = cyclist("cyclist", 1, (0.0, 0.0, 0.0), 0.0, 5.0)
        skin, faces = rider.deformation, rider.mesh.faces
        part = skin.face_part(faces)
        rigid = skin.face_rigid(faces)
        assert torch.equal(part == -2, ~rigid)
        bound = skin.vertex_joint()[faces]  # F×3: the joint each corner is bound to alone
        assert torch.equal(bound[rigid], part[rigid, None].expand(-1, 3))
        assert {BIKE_JOINTS.index(j) for j in ("frame", "wheel_rear", "wheel_front")} <= set(part.tolist())


class TestVehiclesOnALayout:
    """`random_roads.on_layout` bends a random pair's vehicles (built by `random_vehicles.with_kinds` on the
    straight street's trajectories) onto a curve, and turns the T junction's crossing car: their wheels roll
    on the new trajectories (`LanePath`s), the front ones steering by atan(wheelbase · curvature)."""

    @staticmethod
    def moved(kind: str, seed: int = 0) -> list[SceneObject]:
        movers = [
            ConstantVelocity((37.0, -1.75, 0.0), (6.0, 0.0, 0.0)),  # on the curve (from x = 35) at t = 0
            ConstantVelocity((46.0, 1.75, 0.0), (-8.0, 0.0, 0.0), 180.0),
            ConstantVelocity((43.0, 9.0, 0.0), (0.0, -4.0, 0.0), -90.0),
        ]
        street = SceneObject(
            "street", primitives.grid((0.0, -5.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 1, 1), 0
        )
        car = primitives.box((0.0, 0.0, 0.7), (4.2, 1.8, 1.4))
        names = ("ahead", "oncoming", "crossing")
        boxes = [
            SceneObject(name, car, k + 1, path)
            for k, (name, path) in enumerate(zip(names, movers, strict=True))
        ]
        ranges = RoadRanges(layouts=(kind,))
        index = next(i for i in range(50) if draw_road(seed, i, ranges) is not None)
        draw = draw_road(seed, index, ranges)
        vehicles = with_kinds(boxes, seed, index, ("car", "bus"))
        objects, _ = on_layout(draw, [street, *vehicles], OnboardCamera((10.0, -1.75, 1.5), 10.0))
        return [o for o in objects if o.name in names]

    @pytest.mark.parametrize(
        ("kind", "names"), [("curve", {"ahead", "oncoming"}), ("t_junction", {"crossing"})]
    )
    def test_the_front_wheels_steer_with_the_path(self, kind, names):
        steered = set()
        for obj in self.moved(kind):
            path, wheels = obj.trajectory, obj.deformation
            if obj.name not in names:
                continue
            assert isinstance(path, LanePath) and isinstance(wheels, PartMotion)
            for t in (0.25, 0.5, 0.75):
                if any(path.curvature(t + d) != path.curvature(t) for d in (-0.01, 0.01)):
                    continue  # where the curvature jumps (an arc's ends) the numeric odometry blurs it
                for name in ("wheel_front_left", "wheel_front_right"):
                    k = WHEEL_NAMES.index(name)
                    motion = wheels.parts[k].motion
                    assert isinstance(motion, Rolling) and motion.odometer.trajectory is path
                    expected = math.atan(motion.wheelbase * path.curvature(t))
                    axle = motion.pose(t)[:3, 1]  # Rz(δ) Ry(θ) e_y: the axle, turned about +z by δ
                    assert math.isclose(math.atan2(-float(axle[0]), float(axle[1])), expected, abs_tol=1e-6)
                    if abs(expected) > 1e-3:
                        steered.add(obj.name)
        assert steered == names


class TestPartHooks:
    def test_face_part_and_the_packed_face_parts(self):
        mesh = primitives.boxes([(0.0, 0.0, 0.5), (3.0, 0.0, 0.5)], [(1.0, 1.0, 1.0)] * 2, [0, 0])
        half = mesh.verts.shape[0] // 2
        spin = Spin((0.0, 1.0, 0.0), 90.0, (3.0, 0.0, 0.5))
        moving = PartMotion([Part("second", torch.arange(half, 2 * half), spin)])
        faces = mesh.faces
        expected = torch.where(faces[:, 0] >= half, 0, -1)
        assert torch.equal(moving.face_part(faces), expected)
        across = PartMotion([Part("corner", torch.tensor([0]), spin)])  # one vertex of the first box
        assert set(across.face_part(faces).tolist()) == {-2, -1}
        objects = (ground(), SceneObject("boxes", mesh, 1, deformation=moving))
        scene = Scene(objects, CameraRig(CAM, CameraAxes(Static((0.0, 0.0, 1.0)))), 2, fps=FPS)
        assert torch.equal(scene.geometry.face_part, torch.cat((torch.full((32,), -1), expected)))
        rigid = Scene(objects[:1], scene.camera, 2, fps=FPS)
        assert rigid.geometry.face_part is None

    def test_rolling_on_another_trajectory(self):
        built = bus(1)
        straight = ConstantVelocity((0.0, 0.0, 0.0), (5.0, 0.0, 0.0))
        turning = LanePath(CentreLine([Arc(30.0, 90.0)]), 5.0)
        wheels = built.wheel_motion(straight)
        spun = Part("flag", torch.tensor([0]), Spin((0.0, 0.0, 1.0), 10.0))
        moved = PartMotion([*wheels.parts, spun]).on(turning)
        for k, part in enumerate(moved.parts[:4]):
            old = wheels.parts[k].motion
            assert part.motion.odometer.trajectory is turning and part.name == wheels.parts[k].name
            assert (part.motion.radius, part.motion.wheelbase) == (old.radius, old.wheelbase)
            assert torch.equal(part.motion.centre, old.centre) and torch.equal(
                part.verts, wheels.parts[k].verts
            )
        assert moved.parts[4] is spun
        assert math.isclose(moved.parts[0].motion.steering_angle(1.0), math.atan(built.wheelbase / 30.0))
        assert moved.parts[2].motion.steering_angle(1.0) == 0.0
