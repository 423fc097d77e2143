"""training_examples/train_flow.py: the flow network, its loss, training, exact resume and the method."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from torchflow.evaluation.metrics import epe
from torchflow.methods import get_method
from training_examples import train_flow
from training_examples.train_flow import Config, FlowNet, masked_epe, train, warp

TINY = Config(
    size=(32, 48),
    crop=(32, 32),
    batch_size=4,
    reuse=2,
    steps=16,
    warmup=2,
    eval_every=4,
    workers=0,
    progress=False,
    validation=(("S1T1", 0), ("complex-S4T4", 0)),
)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> dict:
    return train(replace(TINY, out=str(tmp_path_factory.mktemp("full"))))


class TestWarp:
    def test_zero_flow_is_identity(self):
        features = torch.rand(2, 3, 5, 7)
        assert torch.allclose(warp(features, torch.zeros(2, 2, 5, 7)), features, atol=1e-6)

    def test_integer_shift_samples_the_shifted_pixel(self):
        features = torch.rand(1, 3, 5, 7)
        flow = torch.zeros(1, 2, 5, 7)
        flow[:, 0], flow[:, 1] = 2.0, -1.0  # (u, v) = (2, -1): output (x, y) reads input (x + 2, y - 1)
        warped = warp(features, flow)
        assert torch.allclose(warped[..., 1:, :-2], features[..., :-1, 2:], atol=1e-6)


class TestCrops:
    def test_crops_and_flips_keep_flow_position_and_images_consistent(self):
        # a batch whose flow is its own pixel position: every crop, flipped or not, must keep flow == coords
        coords = train_flow.pixel_coordinates(32, 48).expand(4, -1, -1, -1)
        batch = {
            "image1": torch.cat((coords, torch.zeros(4, 1, 32, 48)), 1),
            "image2": torch.rand(4, 3, 32, 48),
            "flow": coords.clone(),
            "valid": torch.ones(4, 32, 48, dtype=torch.bool),
        }
        flips = set()
        for step in range(6):
            image1, image2, flow, valid, where = train_flow.crops(batch, TINY, step)
            assert image1.shape == (4, 3, 32, 32) and valid.shape == (4, 32, 32)
            assert torch.equal(flow, where)
            assert torch.equal(where[:, 1], image1[:, 1])  # rows are never flipped
            for b in range(4):
                flipped = not torch.equal(where[b, 0], image1[b, 0])
                assert torch.equal(where[b, 0], -image1[b, 0] if flipped else image1[b, 0])
                flips.add(flipped)
            image1_again = train_flow.crops(batch, TINY, step)[0]
            assert torch.equal(image1, image1_again)  # a function of (seed, step)
        assert flips == {True, False}


class TestLoss:
    def test_masked_epe_is_torchflow_epe(self):
        pred, gt = torch.randn(2, 2, 6, 8), torch.randn(2, 2, 6, 8)
        valid = torch.rand(2, 6, 8) > 0.3
        assert torch.allclose(masked_epe(pred, gt, valid), epe(pred, gt, valid), atol=1e-5)

    def test_multiscale_loss_is_zero_for_the_truth_of_a_constant_flow(self):
        gt = torch.zeros(1, 2, 32, 48)
        gt[:, 0], gt[:, 1] = 1.5, -0.5
        valid = torch.ones(1, 32, 48, dtype=torch.bool)
        flows = [gt[..., ::16, ::16], gt[..., ::8, ::8], gt]
        assert float(train_flow.multiscale_loss(flows, gt, valid)) < 1e-3


class TestFlowNet:
    def test_shapes_and_padding(self):
        torch.manual_seed(0)
        model = FlowNet().eval()
        a, b = torch.rand(2, 3, 32, 48), torch.rand(2, 3, 32, 48)
        with torch.no_grad():
            flows = model(a, b)
            assert [tuple(f.shape) for f in flows] == [(2, 2, 2, 3), (2, 2, 4, 6), (2, 2, 32, 48)]
            assert torch.equal(model.predict(a, b), flows[-1])
            assert model.predict(a[..., :30, :45], b[..., :30, :45]).shape == (2, 2, 30, 45)
        with pytest.raises(ValueError, match="multiples of 16"):
            model(a[..., :30, :], b[..., :30, :])


class TestTraining:
    def test_loss_falls(self, uninterrupted):
        history = uninterrupted["history"]
        assert uninterrupted["step"] == TINY.steps and [h["step"] for h in history] == [0, 4, 8, 12, 16]
        assert history[-1]["train_epe"] < 0.9 * history[1]["train_epe"]
        assert history[-1]["epe"] < history[0]["epe"] == history[0]["zero_epe"]  # starts at zero flow

    def test_resume_reaches_the_same_parameters(self, uninterrupted, tmp_path):
        # stop in the middle of a batch's reuse group (step 7 of groups of 2), then resume
        first = train(replace(TINY, out=str(tmp_path), stop_at=7))
        assert first["step"] == 7
        resumed = train(replace(TINY, out=str(tmp_path), resume=True))
        assert resumed["step"] == TINY.steps
        expected = uninterrupted["model"].state_dict()
        for name, value in resumed["model"].state_dict().items():
            assert torch.equal(value, expected[name]), name
        scores = {h["step"]: h["epe"] for h in resumed["history"]}  # also one at the stop, step 7
        for record in uninterrupted["history"]:
            assert scores[record["step"]] == record["epe"]

    def test_resume_refuses_changed_settings(self, tmp_path):
        train(replace(TINY, out=str(tmp_path), stop_at=1, eval_every=1))
        with pytest.raises(ValueError, match="lr"):
            train(replace(TINY, out=str(tmp_path), resume=True, lr=0.5))

    def test_bad_config(self, tmp_path):
        with pytest.raises(ValueError, match="crop"):
            train(replace(TINY, out=str(tmp_path), crop=(48, 48)))
        with pytest.raises(ValueError, match="size"):
            train(replace(TINY, out=str(tmp_path), size=(30, 48)))


class TestReproducible:
    def test_workers_do_not_change_the_parameters(self, uninterrupted, tmp_path):
        """Batch j is pairs j·B .. j·B + B - 1 however many workers render them, each on one thread."""
        with_workers = train(replace(TINY, out=str(tmp_path), workers=2))
        expected = uninterrupted["model"].state_dict()
        for name, value in with_workers["model"].state_dict().items():
            assert torch.equal(value, expected[name]), name

    def test_the_plot_does_not_depend_on_the_wall_time(self, tmp_path, monkeypatch):
        argv = ["--size", "48x32", "--crop", "32x32", "--batch-size", "2", "--steps", "2", "--warmup", "1"]
        argv += ["--eval-every", "2", "--workers", "0", "--device", "cpu", "--no-progress"]
        assert train_flow.main([*argv, "--out", str(tmp_path / "a")]) == 0
        clock = iter(range(0, 10**9, 1000))  # a machine on which every step takes 1000 s
        monkeypatch.setattr(train_flow.time, "perf_counter", lambda: float(next(clock)))
        assert train_flow.main([*argv, "--out", str(tmp_path / "b")]) == 0
        plots = [(tmp_path / name / "train_flow.png").read_bytes() for name in "ab"]
        assert plots[0] == plots[1]


class TestMethod:
    def test_registered_from_the_file(self, uninterrupted, monkeypatch):
        checkpoint = Path(uninterrupted["out"]) / "checkpoint.pt"
        monkeypatch.setenv(train_flow.CHECKPOINT_ENV, str(checkpoint))
        method = get_method(f"{train_flow.__file__}:method")
        assert method.name == "flownet"
        image1, image2 = torch.rand(3, 30, 40), torch.rand(3, 30, 40)
        flow = method(image1, image2)
        with torch.no_grad():
            expected = uninterrupted["model"].eval().predict(image1[None], image2[None])[0]
        assert flow.shape == (2, 30, 40) and torch.allclose(flow, expected, atol=1e-6)

    def test_missing_checkpoint(self, tmp_path):
        with pytest.raises(FileNotFoundError, match="train_flow.py"):
            train_flow.TrainedFlowNet(tmp_path / "none.pt")(torch.rand(3, 16, 16), torch.rand(3, 16, 16))
