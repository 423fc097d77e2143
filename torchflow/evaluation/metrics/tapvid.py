"""TAP-Vid point-tracking metrics: occlusion accuracy, the fraction of points within δ pixels, and Jaccard.

The definitions of Doersch et al., *TAP-Vid: A Benchmark for Tracking Any Point in a Video* (NeurIPS 2022
Datasets and Benchmarks), with the arguments, shapes, query order and result keys of the TAP-Vid
evaluation code's `compute_tapvid_metrics`, so that one can stand in for the other:

- which frames are scored: in query mode "first" the frames after each track's query frame, in
  "strided" every frame but the query frame;
- occlusion accuracy: the share of scored frames whose predicted occlusion equals the true one;
- `pts_within_δ` (δ in 1, 2, 4, 8, 16 pixels): among the scored frames where the point is visible, the
  share whose predicted position lies strictly within δ of the true one (squared distance < δ²),
  whatever the predicted occlusion; `average_pts_within_thresh` is their mean (δ_avg);
- `jaccard_δ`: true positives / (true positives + false positives + false negatives) over the scored
  frames, a true positive being a visible point predicted visible within δ, a false positive a point
  predicted visible that is occluded or not within δ, and the denominator written as the visible points
  plus the false positives; `average_jaccard` is their mean (AJ).

The paper scores positions in pixels of 256×256 frames: scale the tracks to that raster first (the
metrics take them as they are). A video with no scored frame (or no visible one) gives NaN for the
metrics that divide by that count.
"""

from __future__ import annotations

import numpy as np
import torch

from torchflow.errors import UserError

__all__ = ["QUERY_MODES", "THRESHOLDS", "tapvid"]

THRESHOLDS = (1, 2, 4, 8, 16)
"""The distance thresholds δ of `pts_within_δ` and `jaccard_δ`, in pixels."""
QUERY_MODES = ("first", "strided")


def _as_tensor(value, name: str, dtype: torch.dtype) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        return value.detach().to("cpu", dtype)
    try:
        return torch.as_tensor(np.asarray(value), dtype=dtype)
    except (TypeError, ValueError) as error:
        raise UserError(
            f"{name} must be a numpy array or a torch tensor, got {type(value).__name__}"
        ) from error


def _scored_frames(query_frames: torch.Tensor, frames: int, query_mode: str) -> torch.Tensor:
    """(B, N, T) bool: the frames scored for each track of query frame `query_frames` (B, N)."""
    t = torch.arange(frames)
    if query_mode == "first":
        return t > query_frames[..., None]
    return t != query_frames[..., None]


def tapvid(query_points, gt_occluded, gt_tracks, pred_occluded, pred_tracks, query_mode: str) -> dict:
    """TAP-Vid metrics of predicted tracks against true ones (module docstring).

    Args:
        query_points: (B, N, 3) rows (t, y, x): each track's query frame (rounded to the nearest
            integer) and position (not used by the metrics).
        gt_occluded: (B, N, T) bool, True where the point is occluded (or out of the image).
        gt_tracks: (B, N, T, 2) true positions (x, y) in pixels.
        pred_occluded: (B, N, T) bool predicted occlusion.
        pred_tracks: (B, N, T, 2) predicted positions (x, y).
        query_mode: "first" or "strided" (which frames are scored).

    Returns:
        {"occlusion_accuracy", "pts_within_1", .., "pts_within_16", "jaccard_1", .., "jaccard_16",
        "average_jaccard", "average_pts_within_thresh"}, each (B,) float64, per video: numpy arrays if
        `gt_tracks` is a numpy array, torch tensors if it is a tensor.

    Example:
        >>> metrics = tapvid(queries, occluded, tracks, occluded, tracks, "first")
        >>> float(metrics["average_jaccard"][0])  # a perfect prediction
        1.0
    """
    if query_mode not in QUERY_MODES:
        raise UserError(f"query_mode must be one of {QUERY_MODES}, got {query_mode!r}")
    as_numpy = not isinstance(gt_tracks, torch.Tensor)
    queries = _as_tensor(query_points, "query_points", torch.float64)
    occluded = _as_tensor(gt_occluded, "gt_occluded", torch.bool)
    tracks = _as_tensor(gt_tracks, "gt_tracks", torch.float64)
    predicted_occluded = _as_tensor(pred_occluded, "pred_occluded", torch.bool)
    predicted = _as_tensor(pred_tracks, "pred_tracks", torch.float64)
    if tracks.dim() != 4 or tracks.shape[-1] != 2:
        raise UserError(f"gt_tracks must be (B, N, T, 2), got {tuple(tracks.shape)}")
    b, n, frames, _ = tracks.shape
    for name, value, shape in (
        ("query_points", queries, (b, n, 3)),
        ("gt_occluded", occluded, (b, n, frames)),
        ("pred_occluded", predicted_occluded, (b, n, frames)),
        ("pred_tracks", predicted, (b, n, frames, 2)),
    ):
        if tuple(value.shape) != shape:
            raise UserError(
                f"{name} must be {shape} to match gt_tracks {(b, n, frames, 2)}, got {tuple(value.shape)}"
            )
    query_frames = torch.round(queries[..., 0]).to(torch.int64)
    if bool(((query_frames < 0) | (query_frames >= frames)).any()):
        raise UserError(f"query_points' frames (column 0) must be in [0, {frames - 1}]")
    scored = _scored_frames(query_frames, frames, query_mode)
    visible, predicted_visible = ~occluded, ~predicted_occluded

    def per_video(mask: torch.Tensor) -> torch.Tensor:
        return mask.sum(dim=(1, 2), dtype=torch.float64)

    results = {"occlusion_accuracy": per_video((occluded == predicted_occluded) & scored) / per_video(scored)}
    squared = (predicted - tracks).square().sum(-1)
    visible_scored = per_video(visible & scored)
    for threshold in THRESHOLDS:
        within = squared < threshold**2
        correct = within & visible
        results[f"pts_within_{threshold}"] = per_video(correct & scored) / visible_scored
        true_positives = per_video(correct & predicted_visible & scored)
        false_positives = per_video((~visible | ~within) & predicted_visible & scored)
        results[f"jaccard_{threshold}"] = true_positives / (visible_scored + false_positives)
    results["average_jaccard"] = torch.stack([results[f"jaccard_{t}"] for t in THRESHOLDS]).mean(0)
    results["average_pts_within_thresh"] = torch.stack([results[f"pts_within_{t}"] for t in THRESHOLDS]).mean(
        0
    )
    return {key: value.numpy() for key, value in results.items()} if as_numpy else results
