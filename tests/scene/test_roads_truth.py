"""Street layouts in the random preset (torchflow.scene.random_roads) and the exact ground truth of the
ray-traced references of tests/truth on a curve and through a junction."""

from __future__ import annotations

import pytest
import torch

from tests.scene.test_roads import LAY, SW, H, render, scene_on
from tests.truth.test_occlusion import check_against_reference, render_capturing
from tests.truth.test_tracks import reference_tracks
from torchflow.errors import UserError
from torchflow.scene import LanePath, SceneObject
from torchflow.scene.builders.roads import RoadLayout, road, route
from torchflow.scene.random_furniture import FURNITURE_KINDS
from torchflow.scene.random_roads import RoadRanges, draw_road
from torchflow.scene.random_scenes import PairDraws, RandomRanges, random_pair
from torchflow.scene.trajectory import OnboardCamera
from torchflow.scene.urban import street, vehicle
from torchflow.truth import MASK_OCCLUDED, MASK_VALID


class TestRandomPreset:
    def test_classic_is_todays_street_and_a_drawn_straight_changes_nothing(self):
        mixed = RandomRanges.classic(
            vehicles=(2, 2), furniture=(3, 3), roads=RoadRanges(layouts=("straight", "curve"))
        )
        drew = {"straight": 0, "curve": 0}
        for index in range(6):
            default = random_pair(
                2, index, RandomRanges.classic(vehicles=(2, 2), furniture=(3, 3)), (24, 32)
            )[0]
            assert isinstance(default.camera.trajectory, OnboardCamera)
            building_seed = min(int(PairDraws.take(2, index).buildings * 1000), 999)  # building_seed (0, 999)
            assert torch.equal(default.objects[0].mesh.verts, street(seed=building_seed).verts)
            scene = random_pair(2, index, mixed, (24, 32))[0]
            kind = "straight" if draw_road(2, index, mixed.roads) is None else "curve"
            drew[kind] += 1
            if kind == "straight":
                assert scene.camera.trajectory == default.camera.trajectory
                assert [o.trajectory for o in scene.objects] == [o.trajectory for o in default.objects]
            else:
                assert torch.equal(scene.objects[0].mesh.verts, road(draw_road(2, index, mixed.roads).layout,
                                                                     building_seed).verts)  # fmt: skip
            assert scene.meta == default.meta
        assert min(drew.values()) > 0

    def test_a_curve_keeps_vehicles_in_their_lanes_and_furniture_on_the_sidewalks(self):
        ranges = RandomRanges.classic(
            vehicles=(4, 4), furniture=(12, 12), roads=RoadRanges(layouts=("curve",))
        )
        for index in range(2):
            scene = random_pair(5, index, ranges, (24, 32))[0]
            layout = draw_road(5, index, ranges.roads).layout
            line = route(layout, lane=0.0)
            dense = line.point(torch.linspace(0.0, line.length, 40001, dtype=torch.float64))
            names = [o.name for o in scene.objects]
            assert "crossing" not in names
            for obj in scene.objects[1:]:
                for t in (0.0, 0.5):
                    point = obj.trajectory.pose(t)[:2, 3]
                    lateral = float((dense - point).norm(dim=1).min())
                    if obj.name.split("-")[0] in FURNITURE_KINDS:
                        assert H + 0.3 - 0.01 < lateral < H + SW - 0.3 + 0.01, obj.name
                    else:
                        assert lateral == pytest.approx(H / 2, abs=0.01), obj.name

    def test_junction_furniture_stops_where_the_sidewalk_does(self):
        ranges = RandomRanges.classic(furniture=(24, 24), roads=RoadRanges(layouts=("x_junction",)))
        layout = RoadLayout("x_junction")
        reach = H + layout.corner_m
        for index in range(3):
            scene = random_pair(6, index, ranges, (24, 32))[0]
            for obj in scene.objects:
                if obj.name.split("-")[0] in FURNITURE_KINDS:
                    base = obj.mesh.verts[obj.mesh.verts[:, 2] == 0] @ obj.trajectory.pose(0)[:3, :3].T
                    x = base[:, 0] + obj.trajectory.position[0]
                    assert bool(((x < LAY.cross_x - reach) | (x > LAY.cross_x + reach)).all()), obj.name

    def test_a_t_junctions_crossing_car_turns_right_out_of_the_arm(self):
        ranges = RandomRanges.classic(vehicles=(2, 2), roads=RoadRanges(layouts=("t_junction",)))
        layout = RoadLayout("t_junction")
        centre = torch.tensor([LAY.cross_x - H - layout.corner_m, H + layout.corner_m], dtype=torch.float64)
        car = next(o for o in random_pair(3, 0, ranges, (24, 32))[0].objects if o.name == "crossing")
        straight = random_pair(3, 0, RandomRanges.classic(vehicles=(2, 2)), (24, 32))[0]
        start = next(o for o in straight.objects if o.name == "crossing").trajectory
        up_the_arm = H + layout.corner_m + 5.0  # where it was before it reached the turn
        earlier = car.trajectory.pose((start.start[1] - up_the_arm) / -start.velocity[1])
        assert torch.allclose(earlier[:2, 3], torch.tensor([LAY.cross_x - H / 2, up_the_arm]).double())
        assert car.trajectory.speed(0.0) == -start.velocity[1]
        radii = []
        for t in torch.linspace(0.0, 12.0, 49).tolist():
            pose = car.trajectory.pose(t)
            if pose[1, 3] < centre[1] and pose[0, 3] > centre[0]:  # in the turn
                radii.append(float((pose[:2, 3] - centre).norm()))
            elif pose[0, 3] < centre[0]:  # out of it: the far lane, heading -x
                assert float(pose[1, 3]) == pytest.approx(H / 2) and float(pose[0, 0]) == pytest.approx(-1.0)
        assert radii and radii == pytest.approx([layout.corner_m + H / 2] * len(radii))

    def test_bad_ranges(self):
        with pytest.raises(UserError, match="RoadRanges.layouts"):
            RoadRanges(layouts=("loop",))
        with pytest.raises(UserError, match="RoadRanges.curve_radius_m"):
            RoadRanges(curve_radius_m=(5.0, 10.0))
        with pytest.raises(UserError, match="RandomRanges.roads"):
            random_pair(0, 0, RandomRanges.classic(roads=("curve",)), (24, 32))


class TestExactGroundTruth:
    """The ray-traced references of tests/truth on a curved street with a car driving its lane, and on an
    X junction the camera turns left through while a car turns right ahead of it."""

    def scene(self, kind, size=(48, 64)):
        if kind == "curve":
            layout = RoadLayout("curve", radius_m=25.0, angle_deg=90.0, lead_m=30.0, crosswalks=True)
            car_path, camera = (
                LanePath(route(layout, lane=H / 2), 6.0, 48.0, reverse=True),
                (route(layout), 22.0),
            )
        else:
            layout = RoadLayout("x_junction", crosswalks=True)
            car_path, camera = LanePath(route(layout, "right"), 4.0, 44.0), (route(layout, "left"), 40.0)
        car = SceneObject("car", vehicle(), 1, car_path)
        return scene_on(layout, LanePath(camera[0], 8.0, camera[1], 1.5), [car], size=size, frames=3)

    @pytest.mark.parametrize("kind", ["curve", "x_junction"])
    def test_occlusion_against_every_face(self, kind):
        out, captured = render_capturing(self.scene(kind), 1, ("mask", "mask_backward"))
        for (args, hidden), key in zip(captured, ("mask", "mask_backward"), strict=True):
            check_against_reference(args, hidden)
            assert torch.equal(out[key] == MASK_OCCLUDED, hidden)
        assert any(bool(hidden.any()) for _, hidden in captured)

    @pytest.mark.parametrize("kind", ["curve", "x_junction"])
    def test_flow_against_ray_traced_tracks(self, kind):
        scene = self.scene(kind, (18, 24))
        out = render(scene, 1, ("flow", "mask"))
        v, u = torch.meshgrid(torch.arange(18) + 0.5, torch.arange(24) + 0.5, indexing="ij")
        queries = torch.stack((torch.ones(18 * 24), u.reshape(-1), v.reshape(-1)), 1).double()
        positions, _, surface, _ = reference_tracks(scene, queries, [1, 2])
        valid = (out["mask"] == MASK_VALID).reshape(-1) & surface
        expected = (positions[:, 1] - positions[:, 0])[valid]
        got = out["flow"].reshape(2, -1).T[valid].double()
        assert int(valid.sum()) > 200
        close = (got - expected).abs().amax(1) < 1e-3
        assert float(close.float().mean()) > 0.99
