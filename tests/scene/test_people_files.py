"""People in scene files (`kind = "pedestrian"`, `kind = "cyclist"`) and scenes/crossing.toml."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from torchflow.scene import SceneFileError, load_scene
from torchflow.scene.builders.body import Looks
from torchflow.scene.builders.cyclists import cyclist
from torchflow.scene.builders.people import pedestrian, random_looks
from torchflow.scene.classes import SemanticClass as C
from torchflow.scene.skinning import Skin
from torchflow.truth import render_pair

CROSSING = Path(__file__).resolve().parents[2] / "scenes" / "crossing.toml"

HEAD = """
[scene]
num_frames = 2

[camera]
width = 64
height = 48
focal_mm = 35.0
sensor_width_mm = 36.0

[camera.trajectory]
type = "onboard"
"""

PEOPLE = """
[[objects]]
name = "walker"
id = 1
kind = "pedestrian"
start = [8.0, -1.0, 0.0]
heading_deg = 90.0
speed = 1.2
seed = 4
height = 1.6
shirt = [0.7, 0.1, 0.1]
phase = 0.25

[[objects]]
name = "rider"
id = 2
kind = "cyclist"
start = [10.0, 2.0, 0.0]
heading_deg = -90.0
speed = 5.0
gear = [48, 16]
seed = 3
"""


def load(tmp_path, text: str):
    path = tmp_path / "people.toml"
    path.write_text(HEAD + text)
    return load_scene(path)


def test_kinds_build_the_builders(tmp_path):
    walker, rider = load(tmp_path, PEOPLE).objects
    drawn = random_looks(4)[2]
    looks = Looks(drawn.skin, (0.7, 0.1, 0.1), drawn.trousers, drawn.shoes)
    expected = pedestrian(
        "walker",
        1,
        (8.0, -1.0, 0.0),
        90.0,
        1.2,
        height=1.6,
        build=random_looks(4)[1],
        looks=looks,
        phase=0.25,
    )
    same = cyclist("rider", 2, (10.0, 2.0, 0.0), -90.0, 5.0, gear=(48, 16), seed=3)
    for obj, built in ((walker, expected), (rider, same)):
        assert obj.name == built.name and obj.object_id == built.object_id
        assert torch.equal(obj.mesh.verts, built.mesh.verts)
        assert torch.equal(obj.mesh.vertex_colour, built.mesh.vertex_colour)
        assert torch.equal(obj.trajectory.pose(0.3), built.trajectory.pose(0.3))
        assert torch.equal(
            obj.deformation.verts(0.3, obj.mesh.verts), built.deformation.verts(0.3, built.mesh.verts)
        )


@pytest.mark.parametrize(
    "change, key",
    [
        (("speed = 1.2", "speed = 4.0"), "objects[0].kind"),
        (("phase = 0.25", "phase = 1.5"), "objects[0].kind"),
        (("seed = 4", "seeds = 4"), "objects[0].seeds"),
        (("gear = [48, 16]", "gear = [48.5, 16]"), "objects[1].gear"),
        (("shirt = [0.7, 0.1, 0.1]", "shirt = [0.7, 0.1]"), "objects[0].shirt"),
        (("seed = 3\n", 'seed = 3\n[objects.trajectory]\ntype = "static"\n'), "objects[1].trajectory"),
    ],
)
def test_bad_keys_name_the_key(tmp_path, change, key):
    with pytest.raises(SceneFileError, match=key.replace("[", r"\[").replace("]", r"\]")):
        load(tmp_path, PEOPLE.replace(*change))


def test_crossing_scene_loads_and_shows_people_riders_and_bicycles():
    scene = load_scene(CROSSING)
    assert scene.num_frames >= 48 and scene.deforming
    kinds = {o.name.split("-")[0] for o in scene.objects}
    assert {"walker", "cyclist", "oncoming"} <= kinds
    (figure,) = [o for o in scene.objects if o.name == "walker-glb"]  # the glTF walker, skinned
    assert isinstance(figure.deformation, Skin) and set(figure.mesh.face_class.tolist()) == {int(C.PERSON)}
    assert not torch.equal(
        figure.deformation.verts(0.1, figure.mesh.verts), figure.deformation.verts(0.4, figure.mesh.verts)
    )
    small = scene.with_intrinsics(scene.intrinsics.scaled((60, 80)))
    class_id = render_pair(small, 24, outputs=("class_id",))["class_id"]
    assert {int(C.PERSON), int(C.RIDER), int(C.BICYCLE), int(C.CAR)} <= set(class_id.unique().tolist())
