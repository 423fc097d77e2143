"""`torchflow bench dataset --ranges`: the content cost, run small, and its flag's rules."""

import json

import torch

from torchflow.tools.bench_content import content_cost
from torchflow.tools.cli import main


def test_content_cost_times_each_ranges_on_the_same_pairs(capsys):
    threads = torch.get_num_threads()
    result = content_cost(["classic", "full"], 1, pairs=1, size=(16, 24))
    assert torch.get_num_threads() == threads
    printed = capsys.readouterr().out.strip().splitlines()
    assert json.loads(printed[-1]) == {"bench": "content", "results": [result]}
    assert result["ranges"] == ["classic", "full"] and result["pairs"] == 1 and result["threads"] == 1
    assert all(ms > 0 for ms in result["ms"]) and result["ratio"][0] == 1.0
    assert abs(result["ratio"][1] - result["ms"][1] / result["ms"][0]) < 1e-12
    assert result["faces"][1] > result["faces"][0]  # the furniture's faces
    assert "| full |" in "\n".join(printed)


def test_ranges_needs_the_random_preset(capsys):
    assert main(["bench", "dataset", "--preset", "paper", "--ranges", "classic,full"]) == 2
    assert "--ranges classic,full applies to --preset random, not --preset paper" in capsys.readouterr().err
    assert main(["bench", "dataset", "--preset", "random", "--ranges", "wide"]) == 2
    assert "--ranges" in capsys.readouterr().err
