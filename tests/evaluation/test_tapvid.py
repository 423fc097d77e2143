"""TAP-Vid metrics against hand-computed cases of their published definitions."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import torchflow as tf
from torchflow.errors import UserError
from torchflow.evaluation.metrics.tapvid import THRESHOLDS, tapvid


def one_track(query_frame=0.0):
    """One video, one track over 4 frames: visible at frames 0-2, occluded at 3; predicted everywhere
    visible, 0.5 px off at frame 1, 3 px off at frame 2, exact at 0 and 3."""
    queries = np.array([[[query_frame, 10.0, 20.0]]])
    gt_tracks = np.array([[[[20.0, 10.0], [21.0, 10.0], [22.0, 10.0], [23.0, 10.0]]]])
    gt_occluded = np.array([[[False, False, False, True]]])
    pred_tracks = gt_tracks + np.array([[[[0.0, 0.0], [0.5, 0.0], [0.0, 3.0], [0.0, 0.0]]]])
    pred_occluded = np.zeros_like(gt_occluded)
    return queries, gt_occluded, gt_tracks, pred_occluded, pred_tracks


class TestTapvid:
    def test_a_perfect_prediction_scores_one(self):
        queries, occluded, tracks, _, _ = one_track()
        metrics = tapvid(queries, occluded, tracks, occluded, tracks, "first")
        assert set(metrics) == {
            "occlusion_accuracy", "average_jaccard", "average_pts_within_thresh",
            *(f"pts_within_{t}" for t in THRESHOLDS), *(f"jaccard_{t}" for t in THRESHOLDS),
        }  # fmt: skip
        for value in metrics.values():
            assert isinstance(value, np.ndarray) and value.shape == (1,) and value[0] == 1.0

    def test_query_mode_first_scores_the_frames_after_the_query(self):
        metrics = tapvid(*one_track(0.0), "first")  # frames 1, 2, 3
        assert metrics["occlusion_accuracy"][0] == pytest.approx(2 / 3)  # frame 3 is predicted visible
        within = {1: 1 / 2, 2: 1 / 2, 4: 1.0, 8: 1.0, 16: 1.0}  # of the visible frames 1 and 2
        # true positives / (visible + false positives): frame 3 is a false positive at every δ, frame 2
        # one below 3 px
        jaccard = {1: 1 / 4, 2: 1 / 4, 4: 2 / 3, 8: 2 / 3, 16: 2 / 3}
        for t in THRESHOLDS:
            assert metrics[f"pts_within_{t}"][0] == pytest.approx(within[t])
            assert metrics[f"jaccard_{t}"][0] == pytest.approx(jaccard[t])
        assert metrics["average_pts_within_thresh"][0] == pytest.approx(0.8)
        assert metrics["average_jaccard"][0] == pytest.approx(0.5)

    def test_query_mode_strided_scores_every_frame_but_the_query(self):
        metrics = tapvid(*one_track(1.0), "strided")  # frames 0, 2, 3 (1.0 is the query frame)
        assert metrics["occlusion_accuracy"][0] == pytest.approx(2 / 3)
        assert metrics["pts_within_1"][0] == pytest.approx(1 / 2)  # frame 0 exact, frame 2 3 px off
        assert metrics["jaccard_1"][0] == pytest.approx(1 / 4)
        assert metrics["jaccard_4"][0] == pytest.approx(2 / 3)
        # "first" from frame 1 scores frames 2 and 3 only
        first = tapvid(*one_track(1.0), "first")
        assert first["pts_within_1"][0] == 0.0 and first["pts_within_4"][0] == 1.0
        assert first["occlusion_accuracy"][0] == pytest.approx(1 / 2)

    def test_the_threshold_is_strict(self):
        queries, occluded, tracks, pred_occluded, _ = one_track()
        predicted = tracks + np.array([1.0, 0.0])  # exactly 1 px off everywhere
        metrics = tapvid(queries, occluded, tracks, pred_occluded, predicted, "first")
        assert metrics["pts_within_1"][0] == 0.0 and metrics["pts_within_2"][0] == 1.0

    def test_predicted_occluded_points_are_neither_true_nor_false_positives(self):
        queries, occluded, tracks, _, predicted = one_track()
        all_occluded = np.ones_like(occluded)
        metrics = tapvid(queries, occluded, tracks, all_occluded, predicted, "first")
        assert metrics["jaccard_16"][0] == 0.0  # no true positive over the 2 visible points
        assert metrics["pts_within_16"][0] == 1.0  # positions are scored whatever the occlusion
        assert metrics["occlusion_accuracy"][0] == pytest.approx(1 / 3)

    def test_torch_inputs_give_torch_results_equal_to_numpy(self):
        arrays = one_track()
        tensors = [torch.from_numpy(a) for a in arrays]
        from_numpy, from_torch = tapvid(*arrays, "first"), tapvid(*tensors, "first")
        for key, value in from_numpy.items():
            assert isinstance(from_torch[key], torch.Tensor) and from_torch[key].dtype == torch.float64
            assert from_torch[key].tolist() == value.tolist()

    def test_videos_are_scored_apart(self):
        one = one_track()
        two = [np.concatenate([a, a], axis=0) for a in one]
        two[4][1] = two[2][1]  # the second video's prediction is exact
        metrics = tapvid(*two, "first")
        assert metrics["average_jaccard"].tolist() == pytest.approx([0.5, 2 / 3])

    def test_a_video_without_visible_scored_frames_gives_nan(self):
        queries, occluded, tracks, pred_occluded, predicted = one_track(3.0)  # nothing after frame 3
        metrics = tapvid(queries, occluded, tracks, pred_occluded, predicted, "first")
        assert np.isnan(metrics["occlusion_accuracy"][0]) and np.isnan(metrics["average_jaccard"][0])

    def test_public_name(self):
        assert tf.metrics.tapvid is tapvid

    @pytest.mark.parametrize(
        ("change", "message"),
        [
            (lambda a: {**a, "query_mode": "last"}, "query_mode must be one of"),
            (lambda a: {**a, "gt_tracks": a["gt_tracks"][..., 0]}, r"gt_tracks must be \(B, N, T, 2\)"),
            (lambda a: {**a, "pred_tracks": a["pred_tracks"][:, :, :3]}, "pred_tracks must be"),
            (lambda a: {**a, "gt_occluded": a["gt_occluded"][0]}, "gt_occluded must be"),
            (lambda a: {**a, "query_points": a["query_points"] + np.array([9.0, 0, 0])}, "frames"),
            (lambda a: {**a, "pred_tracks": object()}, "pred_tracks must be a numpy array"),
        ],
    )
    def test_bad_input_names_the_argument(self, change, message):
        names = ("query_points", "gt_occluded", "gt_tracks", "pred_occluded", "pred_tracks")
        arguments = dict(zip(names, one_track(), strict=True), query_mode="first")
        with pytest.raises(UserError, match=message):
            tapvid(**change(arguments))
