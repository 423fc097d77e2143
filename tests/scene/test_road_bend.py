"""A junction after a curve (`RoadLayout.bend_deg`): the junction, its arms, corners and turning routes
are the straight road's junction moved rigidly onto the road after the bend."""

from __future__ import annotations

import math

import pytest
import torch

from torchflow.errors import UserError
from torchflow.scene import load_scene
from torchflow.scene.builders.roads import RoadLayout, centre_line, road, route
from torchflow.scene.classes import SemanticClass
from torchflow.scene.urban import StreetLayout

LAY = StreetLayout(cross_x=60.0, cross_length=40.0, length=140.0)
AT = LAY.cross_x + 5.0  # the junction's centre, metres of centre line


def layouts(kind: str, bend: float):
    straight = RoadLayout(kind, LAY, crosswalks=True)
    bent = RoadLayout(kind, LAY, radius_m=25.0, lead_m=15.0, bend_deg=bend, crosswalks=True)
    return straight, bent


def moved(bent: RoadLayout, xy: torch.Tensor) -> torch.Tensor:
    """Points (N, 2) of the straight road's junction (x = s - 5, y lateral) on the bent road: the rigid
    motion taking the straight road's frame at the junction's centre to the bent road's."""
    line = centre_line(bent)
    x, y, theta = (float(v) for v in line.at(torch.tensor(AT, dtype=torch.float64)))
    c, s = math.cos(theta), math.sin(theta)
    along, lateral = xy[:, 0] - LAY.cross_x, xy[:, 1]
    return torch.stack((x + c * along - s * lateral, y + s * along + c * lateral), 1)


@pytest.mark.parametrize("bend", [35.0, -60.0])
@pytest.mark.parametrize("turn", ["left", "right"])
def test_turning_routes_are_the_straight_junctions_moved(bend, turn):
    straight, bent = layouts("x_junction", bend)
    a, b = route(straight, turn), route(bent, turn)
    ahead = b.length - a.length  # the bend changes the lane's length before the junction only
    begin = LAY.cross_x - LAY.half_road - (0.0 if turn == "left" else straight.corner_m) + 5.0
    q = torch.linspace(begin - 1.0, a.length, 200, dtype=torch.float64)
    torch.testing.assert_close(b.point(q + ahead), moved(bent, a.point(q)), atol=1e-9, rtol=0)
    _, _, heading_a = a.at(q)
    _, _, heading_b = b.at(q + ahead)
    torch.testing.assert_close(
        heading_b - heading_a, torch.full_like(q, math.radians(bend)), atol=1e-12, rtol=0
    )
    # before the junction the turning route is the lane of the main road, round the bend
    s = torch.linspace(0.0, begin + ahead - 0.5, 50, dtype=torch.float64)
    torch.testing.assert_close(b.point(s), route(bent, "straight").point(s), atol=1e-9, rtol=0)


@pytest.mark.parametrize("kind", ["t_junction", "x_junction"])
def test_arms_and_corners_are_the_straight_junctions_moved(kind):
    straight, bent = layouts(kind, 40.0)
    a, b = road(straight, 1), road(bent, 1)
    assert a.num_faces > 0 and b.num_faces > 0

    def near_arms(mesh, centre, heading):  # vertices within 14 m of the junction, off the main road
        xy = mesh.verts[:, :2] - torch.tensor(centre, dtype=torch.float64)
        c, s = math.cos(heading), math.sin(heading)
        along, lateral = xy[:, 0] * c + xy[:, 1] * s, -xy[:, 0] * s + xy[:, 1] * c
        keep = (
            (along.abs() < 14) & (lateral.abs() > LAY.half_road + LAY.sidewalk + 0.1) & (lateral.abs() < 14)
        )
        ground = torch.zeros(mesh.verts.shape[0], dtype=torch.bool)
        ground[mesh.faces[mesh.face_class != SemanticClass.BUILDING].view(-1)] = True  # not the buildings
        return mesh.verts[keep & ground]

    line = centre_line(bent)
    x, y, theta = (float(v) for v in line.at(torch.tensor(AT, dtype=torch.float64)))
    mine = near_arms(b, (x, y), theta)
    theirs = near_arms(a, (LAY.cross_x, 0.0), 0.0)
    assert mine.shape[0] > 50
    expected = torch.cat((moved(bent, theirs[:, :2]), theirs[:, 2:]), 1)

    def keyed(v):
        return sorted(map(tuple, torch.round(v * 1e6).long().tolist()))

    assert keyed(mine) == keyed(expected)


def test_zero_bend_is_the_straight_junction():
    assert torch.equal(
        road(RoadLayout("x_junction", bend_deg=0.0), 2).verts, road(RoadLayout("x_junction"), 2).verts
    )
    plain, zero = (
        route(RoadLayout("t_junction"), "left"),
        route(RoadLayout("t_junction", bend_deg=0.0), "left"),
    )
    assert plain.pieces == zero.pieces and plain.start == zero.start


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"kind": "curve", "bend_deg": 10.0}, "RoadLayout.bend_deg must be 0 but on"),
        ({"bend_deg": 95.0}, r"RoadLayout.bend_deg must be in \[-90, 90\]"),
        ({"bend_deg": 30.0, "radius_m": 5.0}, "RoadLayout.radius_m must be >"),
        ({"bend_deg": 80.0, "lead_m": 60.0}, "RoadLayout.street.cross_x must be .* after the bend"),
        ({"bend_deg": math.nan}, "RoadLayout.bend_deg must be a finite number"),
    ],
)
def test_bad_bends_name_the_field(changes, match):
    values = {"kind": "x_junction", "street": LAY, "bend_deg": 0.0, **changes}
    with pytest.raises(UserError, match=match):
        RoadLayout(**values)


def test_scene_file_key(tmp_path):
    path = tmp_path / "bend.toml"
    path.write_text(
        '[scene]\nnum_frames = 2\n[road]\nlayout = "t_junction"\nbend_deg = -30.0\nradius_m = 30.0\n'
        "lead_m = 10.0\ncross_x = 60.0\nseed = 4\n[camera]\nwidth = 32\nheight = 24\nfx = 30.0\nfy = 30.0\n"
        '[camera.trajectory]\ntype = "lane"\nspeed = 5.0\n'
    )
    scene = load_scene(path)
    layout = RoadLayout("t_junction", StreetLayout(cross_x=60.0), radius_m=30.0, lead_m=10.0, bend_deg=-30.0)
    assert torch.equal(scene.objects[0].mesh.verts, road(layout, 4).verts)
