"""`torchflow bench dataset`'s measurement, run small: every figure is there and sane, and the one-thread
run leaves torch's thread count as it found it."""

import json

import torch

from torchflow.data.dataset import SyntheticDrivingDataset
from torchflow.tools.bench_loader import _Measured, bench_dataset


def test_bench_dataset_reports_loader_worker_and_one_thread_figures(capsys):
    threads = torch.get_num_threads()
    row = bench_dataset("paper", 1, batches=2, batch_size=2, workers=2, size=(24, 32))
    assert torch.get_num_threads() == threads
    printed = capsys.readouterr().out.strip().splitlines()
    assert json.loads(printed[-1]) == {"bench": "dataset", "results": [row]}
    assert "at 32x24" in printed[0] and "one thread alone" in printed[0]
    assert row["pairs"] == 4 and row["size"] == [24, 32] and row["workers"] == 2
    for key in (
        "pairs_per_second",
        "one_thread_pairs_per_second",
        "render_ms_in_worker",
        "peak_rss_mb_per_worker",
    ):
        assert row[key] > 0
    assert abs(row["one_thread_ms"] * row["one_thread_pairs_per_second"] - 1e3) < 1e-6


def test_measured_wrapper_adds_figures_and_keeps_the_sample():
    dataset = SyntheticDrivingDataset(size=(16, 24), supersample=1)
    sample, plain = _Measured(dataset)[3], dataset[3]
    assert sample["render_ms"] > 0 and sample["peak_rss_mb"] > 0
    for key in ("image1", "image2", "flow", "valid"):
        assert torch.equal(sample[key], plain[key])
