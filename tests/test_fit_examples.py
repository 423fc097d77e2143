"""Smoke tests of training_examples/fit_vehicle_pose.py and fit_egomotion.py: a few steps on tiny images."""

from __future__ import annotations

import torch

from training_examples import fit_egomotion, fit_vehicle_pose


def test_vehicle_pose_converges_with_silhouette_gradients():
    history = fit_vehicle_pose.fit(steps=30, size=(48, 64), silhouette=True)
    assert history["loss"][-1] < 0.2 * history["loss"][0]
    assert history["position_error_m"][-1] < 0.5 * history["position_error_m"][0]


def test_vehicle_position_gets_no_gradient_without_them():
    """Flat colours change with the position only at the outline: without antialias d loss / d (x, y) = 0."""
    renderer = fit_vehicle_pose.PoseRenderer((48, 64), silhouette=False)
    truth = torch.tensor(fit_vehicle_pose.TRUE_POSE, dtype=torch.float64)
    target = renderer(truth)
    pose = (truth + torch.tensor(fit_vehicle_pose.START_OFFSET, dtype=torch.float64)).requires_grad_(True)
    (grad,) = torch.autograd.grad(fit_vehicle_pose.pyramid_loss(renderer(pose), target), pose)
    assert grad[:2].abs().max() < 1e-12 * grad[2].abs()  # zero up to rounding in the normals
    history = fit_vehicle_pose.fit(steps=5, size=(48, 64), silhouette=False)
    assert abs(history["position_error_m"][-1] - history["position_error_m"][0]) < 1e-6


def test_egomotion_loss_and_rotation_errors_fall():
    history = fit_egomotion.fit("S4T4", 0, steps=20, size=(60, 80), supersample=1)
    assert history["loss"][-1] < 0.9 * history["loss"][0]
    assert history["pitch_error_deg"][-1] < history["pitch_error_deg"][0]
    assert history["yaw_error_deg"][-1] < history["yaw_error_deg"][0]


def test_the_scripts_write_their_plots_under_out_by_default(tmp_path, monkeypatch):
    """Run from a checkout's root, the defaults write out/<script>.png and leave the committed PNGs alone."""
    monkeypatch.chdir(tmp_path)
    assert (
        fit_vehicle_pose.main(["--steps", "1", "--size", "32x24", "--silhouette-only", "--threads", "1"]) == 0
    )
    assert (
        fit_egomotion.main(["--sequences", "S4T4", "--steps", "1", "--size", "32x24", "--supersample", "1"])
        == 0
    )
    assert sorted(path.name for path in (tmp_path / "out").iterdir()) == [
        "fit_egomotion.png",
        "fit_vehicle_pose.png",
    ]
