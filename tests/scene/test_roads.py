"""Street layouts (torchflow.scene.builders.roads), lane paths (torchflow.scene.paths), their scene-file
keys ([road], trajectories of type "lane") and the random preset's layouts (random_roads)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from torchflow.errors import UserError
from torchflow.scene import CameraAxes, CameraRig, Scene, SceneFileError, SceneObject, load_scene
from torchflow.scene.builders.roads import (
    CROSSWALK_LENGTH,
    LAYOUTS,
    PAINT_UV,
    STRIPE_WIDTH,
    RoadLayout,
    crosswalk_starts,
    road,
    route,
)
from torchflow.scene.classes import SemanticClass as C
from torchflow.scene.materials import Material
from torchflow.scene.paths import Arc, CentreLine, LanePath, Line, Swaying
from torchflow.scene.presets import paper_intrinsics
from torchflow.scene.textures import default_textures
from torchflow.scene.trajectory import OnboardCamera
from torchflow.scene.urban import StreetLayout
from torchflow.truth import render_pair

LAY = StreetLayout()
H, SW, KH = LAY.half_road, LAY.sidewalk, LAY.kerb_height
CURVE = RoadLayout("curve", radius_m=30.0, angle_deg=75.0, lead_m=40.0, crosswalks=True, crosswalk_m=20.0)
ARC_START = (CURVE.lead_m - 5.0, 0.0)
ARC_CENTRE = (CURVE.lead_m - 5.0, CURVE.radius_m)  # a left turn from heading +x


def faces_of(mesh, material=None, cls=None):
    keep = torch.ones(mesh.num_faces, dtype=torch.bool)
    if material is not None:
        keep &= mesh.face_material == int(material)
    if cls is not None:
        keep &= mesh.face_class == int(cls)
    return mesh.faces[keep]


def polar(points, centre=ARC_CENTRE):
    """(distance from the arc's centre, angle turned since the arc's start) of (N, 2+) points."""
    dx, dy = points[:, 0] - centre[0], points[:, 1] - centre[1]
    return torch.hypot(dx, dy), torch.atan2(dx, -dy)  # the start lies straight below the centre


def on_arc(points, margin=0.0):
    _, turned = polar(points)
    return (turned > margin) & (turned < math.radians(CURVE.angle_deg) - margin)


def render(scene, frame=0, outputs=("class_id",)):
    return render_pair(scene, frame, outputs=outputs)


def scene_on(layout, path, objects=(), size=(48, 64), frames=2, seed=1):
    street_object = SceneObject("road", road(layout, seed), 0)
    rig = CameraRig(paper_intrinsics(size), CameraAxes(path))
    return Scene((street_object, *objects), rig, frames, 24.0, textures=default_textures(2))


class TestCentreLine:
    def test_closed_forms_and_offset(self):
        line = CentreLine([Line(10.0), Arc(20.0, 90.0), Line(5.0)], (1.0, 2.0))
        assert line.length == pytest.approx(15.0 + 10.0 * math.pi)
        s = torch.tensor([0.0, 10.0, 10.0 + 10.0 * math.pi, line.length, line.length + 3.0, -2.0])
        x, y, theta = line.at(s)
        expected_x = [1.0, 11.0, 31.0, 31.0, 31.0, -1.0]
        expected_y = [2.0, 2.0, 22.0, 27.0, 30.0, 2.0]
        assert torch.allclose(x, torch.tensor(expected_x, dtype=torch.float64), atol=1e-12)
        assert torch.allclose(y, torch.tensor(expected_y, dtype=torch.float64), atol=1e-12)
        assert torch.allclose(theta[2:5], torch.full((3,), math.pi / 2, dtype=torch.float64))
        middle = line.point(torch.tensor(10.0 + 5.0 * math.pi), -3.0)  # 45° round, 3 m outside the arc
        centre = torch.tensor([11.0, 22.0], dtype=torch.float64)
        assert float((middle - centre).norm()) == pytest.approx(23.0)
        inner = line.offset(4.0)  # to the left: the inside of a left turn
        assert inner.pieces[1].radius == 16.0 and inner.length == pytest.approx(15.0 + 8.0 * math.pi)
        assert torch.allclose(torch.stack(inner.at(inner.length)[:2]), torch.tensor([27.0, 27.0]).double())
        assert CentreLine([Arc(5.0, -90.0)]).offset(-4.0).pieces[0].radius == 1.0

    @pytest.mark.parametrize(
        ("make", "match"),
        [
            (lambda: CentreLine([]), "pieces"),
            (lambda: Arc(0.0, 10.0), "Arc.radius"),
            (lambda: Arc(5.0, 0.0), "Arc.angle_deg"),
            (lambda: Line(math.nan), "Line.length"),
            (lambda: CentreLine([Arc(5.0, 90.0)]).offset(6.0), "lateral"),
            (lambda: LanePath(CentreLine([Line(1.0)]), -1.0), "speed_mps"),
            (lambda: LanePath(CentreLine([Line(1.0)]), 1.0).pose(math.inf), "t must"),
        ],
    )
    def test_bad_input(self, make, match):
        with pytest.raises(UserError, match=match):
            make()


class TestCurve:
    mesh = road(CURVE, seed=2)

    def test_road_edges_kerbs_and_sidewalks_are_concentric_arcs(self):
        mesh, r = self.mesh, CURVE.radius_m
        for material, radii in (
            (Material.ROAD, (r - H, r + H)),
            (Material.SIDEWALK, (r - H - SW, r - H, r + H, r + H + SW)),
            (Material.KERB, (r - H, r + H)),
        ):
            verts = mesh.verts[faces_of(mesh, material).unique()]
            distance, _ = polar(verts[on_arc(verts)])
            nearest = torch.tensor(radii, dtype=torch.float64)[
                (distance[:, None] - torch.tensor(radii)).abs().argmin(1)
            ]
            assert distance.numel() >= 40
            assert torch.allclose(distance, nearest, atol=1e-9), material
        kerb = mesh.verts[faces_of(mesh, Material.KERB).unique()]
        assert set(kerb[:, 2].tolist()) == {0.0, KH}

    def test_uv_runs_along_the_arc_so_the_markings_follow_the_lanes(self):
        mesh = self.mesh
        verts_id = faces_of(mesh, Material.ROAD).unique()
        verts, uv = mesh.verts[verts_id], mesh.uv[verts_id]
        keep = on_arc(verts) & (uv != torch.tensor(PAINT_UV, dtype=torch.float64)).any(1)
        distance, turned = polar(verts[keep])
        assert torch.allclose(uv[keep, 0], CURVE.lead_m + CURVE.radius_m * turned, atol=1e-9)
        assert torch.allclose(uv[keep, 1], H + (CURVE.radius_m - distance), atol=1e-9)  # 0 at the right edge

    def test_buildings_stand_behind_the_sidewalks_and_the_whole_street_faces_up(self):
        mesh = self.mesh
        building = faces_of(mesh, cls=C.BUILDING)
        assert building.shape[0] % 12 == 0 and building.shape[0] >= 12 * 20
        corners = mesh.verts[building.unique()]
        distance, _ = polar(corners[on_arc(corners, 0.2)])
        assert bool(((distance < CURVE.radius_m - H - SW - LAY.setback + 1e-9)
                     | (distance > CURVE.radius_m + H + SW + LAY.setback - 1e-9)).all())  # fmt: skip
        ground = torch.isin(mesh.face_material, torch.tensor([Material.ROAD, Material.SIDEWALK]))
        a, b, c = (mesh.verts[mesh.faces[ground, k]] for k in range(3))
        assert bool((torch.linalg.cross(b - a, c - a)[:, 2] > 0).all())

    def test_crosswalk_stripes(self):
        mesh = self.mesh
        stripe = (mesh.uv == torch.tensor(PAINT_UV, dtype=torch.float64)).all(1)
        faces = mesh.faces[stripe[mesh.faces].all(1)]
        assert bool((mesh.face_material[stripe[mesh.faces].all(1)] == Material.ROAD).all())
        verts = mesh.verts[faces.unique()]
        start = CURVE.crosswalk_m - 5.0
        assert float(verts[:, 0].min()) == start and float(verts[:, 0].max()) == start + CROSSWALK_LENGTH
        edges = sorted(set(verts[:, 1].tolist()))
        assert len(edges) == 2 * 7
        widths = torch.tensor(edges, dtype=torch.float64).view(7, 2).diff(dim=1).view(-1)
        assert torch.allclose(widths, torch.full((7,), STRIPE_WIDTH, dtype=torch.float64))
        assert edges[0] == pytest.approx(-H + 0.25) and edges[-1] == pytest.approx(H - 0.25)
        # the asphalt before the crosswalk meets it on the same vertices, bit for bit: no crack
        road_verts = mesh.verts[faces_of(mesh, Material.ROAD).unique()]
        at_start = road_verts[road_verts[:, 0] == start]
        assert torch.unique(at_start, dim=0).shape[0] == 2 + 2 * 7

    def test_rendered_class_map(self):
        path = LanePath(route(CURVE), 6.0, CURVE.crosswalk_m - 9.0, 1.5)
        scene = scene_on(CURVE, path, size=(48, 64))
        class_id = render(scene)["class_id"]
        seen = set(class_id.unique().tolist())
        assert {C.ROAD, C.SIDEWALK, C.BUILDING, C.SKY, C.LANE_MARKING} <= seen
        # the middle of a stripe (y in [-1.25, -0.75]) and of the gap beside it
        camera_T_world = torch.linalg.inv(scene.camera_pose(0))
        cam = scene.intrinsics
        x = CURVE.crosswalk_m - 5.0 + CROSSWALK_LENGTH / 2
        for y, expected in ((-1.0, C.LANE_MARKING), (-0.5, C.ROAD)):
            p = camera_T_world @ torch.tensor([x, y, 0.0, 1.0], dtype=torch.float64)
            u, v = cam.fx * p[0] / p[2] + cam.cx, cam.fy * p[1] / p[2] + cam.cy
            assert int(class_id[int(v), int(u)]) == expected


class TestJunctions:
    @pytest.mark.parametrize("kind", ["t_junction", "x_junction"])
    def test_crossing_road_corners_and_crosswalks(self, kind):
        layout = RoadLayout(kind, crosswalks=True)
        mesh, cx, rc = road(layout, 0), LAY.cross_x, layout.corner_m
        roads = faces_of(mesh, cls=C.ROAD)
        centroid = mesh.verts[roads].mean(1)
        arm = centroid[:, 1].abs() > H + rc
        assert bool(((centroid[arm, 0] - cx).abs() < H).all())  # the arm has the main road's width
        ys = mesh.verts[roads][..., 1]
        assert float(ys.max()) == pytest.approx(LAY.cross_length)
        assert float(ys.min()) == pytest.approx(-LAY.cross_length if kind == "x_junction" else -H)
        plain = faces_of(mesh, Material.ROAD_PLAIN)
        box = mesh.verts[plain].mean(1)
        in_box = ((box[:, 0] - cx).abs() < H) & (box[:, 1].abs() < H)
        assert bool(in_box.any()) == (kind == "x_junction")  # the X's square has no markings
        # each corner's kerb lies on a quarter circle of radius corner_m tangent to both roads' edges
        kerb = mesh.verts[faces_of(mesh, Material.KERB).unique()]
        for sx, sy in [(1.0, 1.0), (-1.0, 1.0)] + (
            [(1.0, -1.0), (-1.0, -1.0)] if kind == "x_junction" else []
        ):
            centre = torch.tensor([cx + sx * (H + rc), sy * (H + rc)], dtype=torch.float64)
            quadrant = ((kerb[:, 0] - cx) * sx > H - 1e-9) & (kerb[:, 0] - cx).abs().lt(H + rc - 1e-9)
            quadrant &= (kerb[:, 1] * sy > H - 1e-9) & (kerb[:, 1].abs() < H + rc - 1e-9)
            distance = (kerb[quadrant, :2] - centre).norm(dim=1)
            assert distance.numel() >= 10 and torch.allclose(distance, torch.full_like(distance, rc))
        stripes = (mesh.uv == torch.tensor(PAINT_UV, dtype=torch.float64)).all(1)[mesh.faces].all(1)
        crosswalks = 2 + len(layout.arms)  # 7 stripes each, of two quads along their 3 m (stations <= 2 m)
        assert int(stripes.sum()) == crosswalks * 7 * 2 * 2
        assert sum(len(v) for v in crosswalk_starts(layout).values()) == crosswalks

    def test_routes_stay_in_their_lanes_through_the_junction(self):
        layout = RoadLayout("x_junction")
        cx, rc = LAY.cross_x, layout.corner_m
        for turn, centre, radius, end_x in (
            ("left", (cx - H, H), H + H / 2, cx + H / 2),
            ("right", (cx - H - rc, -H - rc), rc + H / 2, cx - H / 2),
        ):
            path = LanePath(route(layout, turn), 5.0, 0.0)
            begin = centre[0] + 5.0  # the arc's start (at x = centre x), arc length from x = -5
            for t in torch.linspace(0, (begin + radius * math.pi / 2) / 5.0, 9)[1:-1].tolist():
                pose = path.pose(t)
                x, y = float(pose[0, 3]), float(pose[1, 3])
                forward = pose[:3, 0]
                if x < centre[0]:  # before the turn: the ego lane, heading +x
                    assert y == pytest.approx(-H / 2) and torch.allclose(
                        forward, torch.tensor([1.0, 0, 0]).double()
                    )
                    continue
                radial = torch.tensor([x - centre[0], y - centre[1], 0.0], dtype=torch.float64)
                assert float(radial.norm()) == pytest.approx(radius)
                assert float(forward @ radial) == pytest.approx(0.0, abs=1e-12)  # heading = tangent
            after = path.pose((begin + radius * math.pi / 2 + 10.0) / 5.0)
            assert float(after[0, 3]) == pytest.approx(end_x)
            sign = 1.0 if turn == "left" else -1.0
            assert torch.allclose(after[:3, 0], torch.tensor([0.0, sign, 0.0]).double(), atol=1e-12)

    def test_turns_need_an_arm(self):
        with pytest.raises(UserError, match="turn 'right'"):
            route(RoadLayout("t_junction"), "right")
        with pytest.raises(UserError, match="turn 'left'"):
            route(CURVE, "left")


class TestLanePath:
    path = LanePath(route(CURVE), 7.0, 10.0, 1.5)

    def test_stays_in_the_lane_with_the_tangent_heading(self):
        r = CURVE.radius_m + H / 2  # the right lane of a left turn
        for t in torch.linspace(0.0, 12.0, 41).tolist():
            pose = self.path.pose(t)
            s = 10.0 + 7.0 * t
            assert self.path.distance(t) == pytest.approx(7.0 * t) and self.path.speed(t) == 7.0
            point = pose[:3, 3]
            assert float(point[2]) == 1.5
            distance, turned = polar(point[None])
            if 0 < float(turned) < math.radians(CURVE.angle_deg):
                assert float(distance) == pytest.approx(r)
                assert self.path.curvature(t) == pytest.approx(1 / r)
                radial = torch.tensor([point[0] - ARC_CENTRE[0], point[1] - ARC_CENTRE[1], 0.0]).double()
                assert float(pose[:3, 0] @ radial) == pytest.approx(0.0, abs=1e-9)
            elif s < CURVE.lead_m:
                assert float(point[1]) == pytest.approx(-H / 2) and self.path.curvature(t) == 0.0

    def test_continuous_at_real_valued_times_and_joints(self):
        joint = (CURVE.lead_m - 10.0) / 7.0  # where the lead meets the arc
        for t in (joint, joint + route(CURVE).pieces[1].length / 7.0, 0.3183, 2.0 / 3.0):
            a, b = self.path.pose(t - 1e-7), self.path.pose(t + 1e-7)
            assert float((a - b).abs().max()) < 1e-5
        reverse = LanePath(route(CURVE), 7.0, 50.0, reverse=True)
        ahead = self.path.pose((50.0 - 7.0 - 10.0) / 7.0)
        assert torch.allclose(reverse.pose(1.0)[:3, 3], ahead[:3, 3] - torch.tensor([0, 0, 1.5]).double())
        assert torch.allclose(reverse.pose(1.0)[:3, 0], -ahead[:3, 0])

    def test_swaying_is_onboard_cameras_perturbation_on_a_straight_lane(self):
        line = CentreLine([Line(100.0)], (-5.0, -1.75))
        onboard = OnboardCamera((0.0, -1.75, 1.5), 4.0, 0.0, 0.3, 0.2, 0.5)
        swaying = CameraAxes(Swaying(LanePath(line, 4.0, 5.0, 1.5), 0.3, 0.2, 0.5))
        for t in (0.0, 0.13, 1.7):
            assert torch.allclose(swaying.pose(t), onboard.pose(t), atol=1e-12)


class TestSceneFiles:
    def write(
        self, tmp_path, road_keys="", trajectory='type = "lane"\nspeed = 6.0\nstart_m = 12.0', extra=""
    ):
        text = (
            "[scene]\nnum_frames = 2\n\n[camera]\nwidth = 32\nheight = 24\nfocal_mm = 35.0\n"
            f"sensor_width_mm = 36.0\n\n[camera.trajectory]\n{trajectory}\n\n[road]\n{road_keys}\n{extra}"
        )
        path = tmp_path / "road.toml"
        path.write_text(text)
        return path

    def test_keys_build_the_layout_and_the_camera_route(self, tmp_path):
        keys = 'layout = "x_junction"\ncorner_m = 8.0\ncrosswalks = true\nseed = 4\nid = 3\nname = "town"'
        path = self.write(tmp_path, keys, 'type = "lane"\nroute = "left"\nspeed = 6.0\nstart_m = 12.0')
        path.write_text(path.read_text() + '\n[[objects]]\nname = "car"\nid = 1\nkind = "vehicle"\n'
                        '[objects.trajectory]\ntype = "lane"\nspeed = 3.0\nreverse = true\nstart_m = 60.0\n'
                        "lane_m = 1.75\n")  # fmt: skip
        scene = load_scene(path)
        layout = RoadLayout("x_junction", corner_m=8.0, crosswalks=True)
        expected = road(layout, 4)
        town, car = scene.objects
        assert (town.name, town.object_id) == ("town", 3)
        assert torch.equal(town.mesh.verts, expected.verts) and torch.equal(town.mesh.uv, expected.uv)
        camera = CameraAxes(LanePath(route(layout, "left"), 6.0, 12.0, 1.5))
        for frame in (0, 1, 0.5):
            assert torch.equal(scene.camera_pose(frame), camera.pose(frame / 24))
        assert torch.equal(
            car.trajectory.pose(0.5), LanePath(route(layout, lane=1.75), 3.0, 60.0, 0.0, True).pose(0.5)
        )

    def test_the_example_file(self):
        scene = load_scene(Path(__file__).resolve().parents[2] / "docs" / "images" / "roads.toml")
        layout = RoadLayout("curve", radius_m=40.0, angle_deg=70.0, crosswalks=True, crosswalk_m=30.0)
        assert [o.name for o in scene.objects] == ["road", "oncoming"] and scene.num_frames == 48
        assert torch.equal(scene.objects[0].mesh.verts, road(layout, 5).verts)
        camera = CameraAxes(LanePath(route(layout), 6.0, 20.0, 1.5))
        assert torch.equal(scene.camera_pose(47), camera.pose(47 / 24))

    def test_a_curve_with_defaults(self, tmp_path):
        scene = load_scene(self.write(tmp_path, 'layout = "curve"\nradius_m = 50.0\nangle_deg = -45.0'))
        expected = road(RoadLayout("curve", radius_m=50.0, angle_deg=-45.0), 0)
        assert torch.equal(scene.objects[0].mesh.verts, expected.verts)
        assert scene.objects[0].object_id == 0

    @pytest.mark.parametrize(
        ("road_keys", "trajectory", "extra", "match"),
        [
            ('layout = "spiral"', None, "", "road.layout"),
            ('layout = "curve"\nradius_m = 5.0', None, "", "road.layout: RoadLayout.radius_m"),
            ('layout = "curve"\nradius = 50.0', None, "", "road.radius: unknown key"),
            ('layout = "curve"', 'type = "lane"\nroute = "right"', "", "camera.trajectory.route"),
            ("crosswalks = 1", None, "", "road.crosswalks"),
            ("", 'type = "lane"\nsped = 3.0', "", "camera.trajectory.sped"),
            ("", None, '[[objects]]\nname = "b"\nid = 0\nkind = "box"\ncenter = [0, 0, 0]\nsize = [1, 1, 1]',
             r"objects\[0\].id: expected an id not used by another object \(\[road\]\)"),
        ],
    )  # fmt: skip
    def test_bad_keys_name_the_file_and_key(self, tmp_path, road_keys, trajectory, extra, match):
        path = self.write(tmp_path, road_keys, trajectory or 'type = "lane"', extra)
        with pytest.raises(SceneFileError, match=f"road.toml: {match}"):
            load_scene(path)

    def test_a_lane_needs_a_road(self, tmp_path):
        path = self.write(tmp_path)
        path.write_text(path.read_text().replace("[road]", ""))
        with pytest.raises(SceneFileError, match="camera.trajectory.type: .*no \\[road\\] table"):
            load_scene(path)


@pytest.mark.parametrize("kind", LAYOUTS)
def test_deterministic_by_seed(kind):
    layout = RoadLayout(kind, crosswalks=kind != "straight")
    a, b, other = road(layout, 7), road(layout, 7), road(layout, 8)
    assert torch.equal(a.verts, b.verts) and torch.equal(a.faces, b.faces) and torch.equal(a.uv, b.uv)
    assert not (a.verts.shape == other.verts.shape and torch.equal(a.verts, other.verts))
