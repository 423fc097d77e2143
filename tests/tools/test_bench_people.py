"""`torchflow bench people`, run small: the command reaches the benchmark, the rigid copy has no
deformation and is otherwise the scene, and every figure is there."""

import json

import pytest

from torchflow.scene import load_scene
from torchflow.tools.bench_people import SCENE, rigid_copy
from torchflow.tools.cli import main


def test_rigid_copy_switches_every_deformation_off():
    scene = load_scene(SCENE)
    rigid = rigid_copy(scene)
    assert scene.deforming and not rigid.deforming
    assert [(o.name, o.mesh, o.trajectory) for o in rigid.objects] == [
        (o.name, o.mesh, o.trajectory) for o in scene.objects
    ]


def test_bench_people_prints_a_line_and_a_record(capsys):
    assert main(["bench", "people", "--frames", "0", "--repeats", "1", "--size", "32x24"]) == 0
    line, record = capsys.readouterr().out.strip().splitlines()
    (row,) = json.loads(record)["results"]
    assert "crossing.toml" in line and "32x24" in line and row["size"] == [24, 32] and row["frames"] == [0]
    assert row["deforming_objects"] == 6 and row["vertex_work_ms_per_pair"] > 0
    assert row["ratio"] == pytest.approx(row["deformation_ms_per_pair"] / row["rigid_ms_per_pair"])
