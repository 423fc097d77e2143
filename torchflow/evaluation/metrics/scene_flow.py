"""KITTI 2015 scene-flow metrics: D1, D2, Fl and SF outlier rates over all and non-occluded pixels.

Menze & Geiger, "Object Scene Flow for Autonomous Vehicles", CVPR 2015, and the KITTI 2015 devkit
(`evaluate_scene_flow.m`): a disparity pixel is an outlier when its error is > 3 px and > 5 % of the
true disparity, a flow pixel when its end-point error is > 3 px and > 5 % of the true flow's length
(`torchflow.evaluation.metrics.fl_all`); a scene-flow pixel is an outlier when it is one for any of D1,
D2 and Fl, scored where all three have ground truth.

- D1: disparity at frame t on the left grid of t.
- D2: disparity at frame t + 1 of the point seen at each pixel of t, still on the grid of t (KITTI's
  disp_1; a method gets it by sampling its t + 1 disparity at pixel + its flow, `warp_disparity`).
- Fl: forward flow t -> t + 1.

Non-finite and negative predictions: a scored pixel whose predicted disparity is NaN, ±inf or negative
(a stereo method's "no match") has error +inf and is an outlier, as a non-finite flow is for the flow
metrics. The devkit instead fills such pixels by background interpolation; scoring them as outliers is
stricter and cannot be gamed by giving up on hard pixels. Ground truth that is NaN is never scored.

`scene_flow_masks` forms the "all" (KITTI's occ) and "noc" selections from `torchflow.render_pair`'s
outputs; the metric functions take any bool selection.
"""

from __future__ import annotations

import math

import torch

from torchflow.errors import UserError
from torchflow.evaluation.metrics.flow import FL_ABSOLUTE_PX, FL_RELATIVE, endpoint_error_map

__all__ = [
    "SCENE_FLOW_METRICS",
    "SCENE_FLOW_METRIC_KEYS",
    "SELECTIONS",
    "d1",
    "d2",
    "disparity_error_map",
    "disparity_outliers",
    "fl",
    "flow_outliers",
    "scene_flow_masks",
    "scene_flow_metrics",
    "sf",
    "warp_disparity",
]

SCENE_FLOW_METRICS = ("d1", "d2", "fl", "sf")
SELECTIONS = ("all", "noc")
SCENE_FLOW_METRIC_KEYS = tuple(f"{m}_{s}" for m in SCENE_FLOW_METRICS for s in SELECTIONS)
"""The keys of `scene_flow_metrics`' result, in its order."""


def _batched_map(value: torch.Tensor, name: str) -> torch.Tensor:
    if value.dim() == 2:
        value = value[None]
    if value.dim() != 3:
        raise UserError(f"{name} must be (H, W) or (B, H, W), got {tuple(value.shape)}")
    return value


def disparity_error_map(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """(B, H, W) |pred - gt| in pixels (B added for unbatched input); +inf where pred is NaN, infinite or
    negative (no match), NaN where gt is not finite."""
    pred, gt = _batched_map(pred, "pred"), _batched_map(gt, "gt")
    if pred.shape != gt.shape:
        raise UserError(
            f"pred and gt must have the same shape, got {tuple(pred.shape)} and {tuple(gt.shape)}"
        )
    error = (pred - gt).abs().masked_fill(~torch.isfinite(pred) | (pred < 0), math.inf)
    return error.masked_fill(~torch.isfinite(gt), math.nan)


def disparity_outliers(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """(B, H, W) bool: error > 3 px and > 5 % of |gt| (KITTI 2015 D1/D2); False where gt is not finite."""
    error = disparity_error_map(pred, gt)
    gt = _batched_map(gt, "gt")
    return (error > FL_ABSOLUTE_PX) & (error > FL_RELATIVE * gt.abs())


def flow_outliers(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """(B, H, W) bool: end-point error > 3 px and > 5 % of |gt| (KITTI 2015 Fl); pred (2, H, W) or
    (B, 2, H, W), +inf error (an outlier) where it is not finite; False where gt is not finite."""
    error = endpoint_error_map(pred, gt)
    gt = gt[None] if gt.dim() == 3 else gt
    return (error > FL_ABSOLUTE_PX) & (error > FL_RELATIVE * torch.hypot(gt[:, 0], gt[:, 1]))


def _selection(finite: torch.Tensor, valid: torch.Tensor | None) -> torch.Tensor:
    """(B, H, W) bool: `finite` (the pixels with ground truth) and `valid` when given, shapes checked."""
    if valid is None:
        return finite
    valid = _batched_map(valid, "valid").to(dtype=torch.bool, device=finite.device)
    if valid.shape != finite.shape:
        raise UserError(
            f"valid must be (H, W) or (B, H, W) matching {tuple(finite.shape)}, got {tuple(valid.shape)}"
        )
    return finite & valid


def _rate(outliers: torch.Tensor, select: torch.Tensor) -> torch.Tensor:
    """Percentage of `outliers` over `select`; NaN when the selection is empty."""
    outliers = outliers[select]
    if outliers.numel() == 0:
        return torch.full((), math.nan, dtype=torch.float64)
    return 100.0 * outliers.double().mean()


def d1(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """KITTI 2015 D1: percentage of disparity outliers (error > 3 px and > 5 % of gt) at frame t.

    Args:
        pred: (H, W) or (B, H, W) predicted disparity in pixels (NaN or negative: no match, an outlier).
        gt: the true disparity, same shape; NaN pixels are never scored.
        valid: (H, W) or (B, H, W) bool selection, or None for every pixel with finite gt.

    Returns:
        0-d float64 percentage in [0, 100]; NaN when no pixel is selected.

    Example:
        >>> d1(torch.tensor([[10.0, 20.0]]), torch.tensor([[10.0, 10.0]]))
        tensor(50., dtype=torch.float64)
    """
    outliers = disparity_outliers(pred, gt)
    finite = torch.isfinite(_batched_map(gt, "gt"))
    return _rate(outliers, _selection(finite, valid))


def d2(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """KITTI 2015 D2: the D1 rule on the disparity at t + 1 of each pixel of t (on the grid of t).

    Args and Returns as `d1`.
    """
    return d1(pred, gt, valid)


def fl(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """KITTI 2015 Fl: percentage of flow outliers, as `torchflow.evaluation.metrics.fl_all` (float64).

    Args:
        pred, gt: (2, H, W) or (B, 2, H, W) flows in pixels.
        valid: (H, W) or (B, H, W) bool, or None for every pixel with finite gt.
    """
    outliers = flow_outliers(pred, gt)
    finite = torch.isfinite(gt[None] if gt.dim() == 3 else gt).all(1)
    return _rate(outliers, _selection(finite, valid))


def sf(
    disparity: torch.Tensor,
    disparity_next: torch.Tensor,
    flow: torch.Tensor,
    gt_disparity: torch.Tensor,
    gt_disparity_next: torch.Tensor,
    gt_flow: torch.Tensor,
    valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """KITTI 2015 SF: percentage of pixels that are an outlier of D1, D2 or Fl, over the pixels where all
    three ground truths are finite (and `valid`, when given).

    Args:
        disparity, disparity_next: (H, W) or (B, H, W) predictions of D1 and D2; flow (2, H, W) or
            (B, 2, H, W).
        gt_disparity, gt_disparity_next, gt_flow: the truths, same shapes.
        valid: bool selection, or None.

    Returns:
        0-d float64 percentage; NaN when no pixel is selected.
    """
    outliers = (
        disparity_outliers(disparity, gt_disparity)
        | disparity_outliers(disparity_next, gt_disparity_next)
        | flow_outliers(flow, gt_flow)
    )
    gt_flow = gt_flow[None] if gt_flow.dim() == 3 else gt_flow
    finite = (
        torch.isfinite(_batched_map(gt_disparity, "gt_disparity"))
        & torch.isfinite(_batched_map(gt_disparity_next, "gt_disparity_next"))
        & torch.isfinite(gt_flow).all(1)
    )
    return _rate(outliers, _selection(finite, valid))


def scene_flow_masks(truth: dict) -> dict[str, torch.Tensor]:
    """The "all" and "noc" selections of D1, D2, Fl and SF from `torchflow.render_pair`'s outputs.

    - d1_all: finite "disparity" (every surface point; KITTI's disp_occ_0 also scores pixels the right
      camera does not see); d1_noc: "disparity_valid" (seen by the right camera of t).
    - d2_all: finite "disparity_next"; d2_noc: "valid" & "disparity_valid" (seen by the left camera of
      t + 1 and the right camera of t; render_pair has no right-view mask of t + 1 on the grid of t).
    - fl_all: finite "flow_all" when the dict holds it (render_pair's "flow" rendered without a mask,
      which keeps the motion of points hidden at t + 1), else finite "flow"; fl_noc: "valid".
    - sf_all: d1_all & d2_all & fl_all; sf_noc: d1_noc & d2_noc & fl_noc.

    Args:
        truth: a dict with "disparity", "disparity_next", "disparity_valid", "flow" and "valid" (and
            optionally "flow_all"), as `render_pair` gives them.

    Returns:
        {"d1_all", "d1_noc", ..., "sf_noc"}: (H, W) bool each.
    """
    missing = [
        k for k in ("disparity", "disparity_next", "disparity_valid", "flow", "valid") if k not in truth
    ]
    if missing:
        raise UserError(f"truth lacks {', '.join(missing)}; render the pair with these outputs")
    flow_all = truth.get("flow_all", truth["flow"])
    masks = {
        "d1_all": torch.isfinite(truth["disparity"]),
        "d1_noc": truth["disparity_valid"].bool() & torch.isfinite(truth["disparity"]),
        "d2_all": torch.isfinite(truth["disparity_next"]),
        "d2_noc": truth["valid"].bool()
        & truth["disparity_valid"].bool()
        & torch.isfinite(truth["disparity_next"]),
        "fl_all": torch.isfinite(flow_all).all(0),
        "fl_noc": truth["valid"].bool() & torch.isfinite(truth["flow"]).all(0),
    }
    for selection in SELECTIONS:
        masks[f"sf_{selection}"] = (
            masks[f"d1_{selection}"] & masks[f"d2_{selection}"] & masks[f"fl_{selection}"]
        )
    return masks


def warp_disparity(disparity_next: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    """The disparity of t + 1 (on its own grid) sampled at each pixel of t plus `flow`, bilinearly: a
    method's D2 from its stereo disparity of t + 1 and its flow. NaN where pixel + flow leaves the image,
    the flow is not finite, or a bilinear neighbour of non-zero weight is NaN or negative.

    Args:
        disparity_next: (H, W) disparity of frame t + 1 in pixels.
        flow: (2, H, W) forward flow t -> t + 1 in pixels.

    Returns:
        (H, W) float32 disparity on the grid of t.
    """
    if disparity_next.dim() != 2 or flow.shape != (2, *disparity_next.shape):
        raise UserError(
            f"disparity_next must be (H, W) and flow (2, H, W), got {tuple(disparity_next.shape)} and "
            f"{tuple(flow.shape)}"
        )
    height, width = disparity_next.shape
    source = disparity_next.float()
    source = torch.where(torch.isfinite(source) & (source >= 0), source, math.nan)
    rows, columns = torch.meshgrid(
        torch.arange(height, device=flow.device), torch.arange(width, device=flow.device), indexing="ij"
    )
    x, y = columns + flow[0].float(), rows + flow[1].float()
    inside = (
        torch.isfinite(x) & torch.isfinite(y) & (x >= 0) & (x <= width - 1) & (y >= 0) & (y <= height - 1)
    )
    x, y = torch.where(inside, x, 0.0), torch.where(inside, y, 0.0)
    x0, y0 = x.floor().long().clamp(max=width - 2 if width > 1 else 0), y.floor().long()
    y0 = y0.clamp(max=height - 2 if height > 1 else 0)
    x1, y1 = (x0 + 1).clamp(max=width - 1), (y0 + 1).clamp(max=height - 1)
    wx, wy = x - x0, y - y0
    value = torch.zeros_like(x)
    for row, column, weight in ((y0, x0, (1 - wx) * (1 - wy)), (y0, x1, wx * (1 - wy)),
                                (y1, x0, (1 - wx) * wy), (y1, x1, wx * wy)):  # fmt: skip
        # a neighbour of weight 0 (an integer position) cannot make the sample NaN
        value = value + torch.where(weight > 0, source[row, column] * weight, 0.0)
    return torch.where(inside, value, math.nan)


def scene_flow_metrics(
    disparity: torch.Tensor, disparity_next: torch.Tensor, flow: torch.Tensor, truth: dict
) -> dict[str, float]:
    """D1, D2, Fl and SF over "all" and "noc" (`scene_flow_masks`) of one pair.

    Args:
        disparity: (H, W) predicted disparity of t; disparity_next: (H, W) predicted disparity of t + 1 on
            the grid of t (e.g. `warp_disparity`); flow: (2, H, W) predicted flow.
        truth: `render_pair`'s outputs as `scene_flow_masks` needs them.

    Returns:
        {"d1_all", "d1_noc", "d2_all", "d2_noc", "fl_all", "fl_noc", "sf_all", "sf_noc"}: percentages as
        Python floats, NaN where a selection is empty.
    """
    masks = scene_flow_masks(truth)
    flow_all = truth.get("flow_all", truth["flow"])
    result = {}
    for selection in SELECTIONS:
        gt_flow = flow_all if selection == "all" else truth["flow"]
        result[f"d1_{selection}"] = float(d1(disparity, truth["disparity"], masks[f"d1_{selection}"]))
        result[f"d2_{selection}"] = float(
            d2(disparity_next, truth["disparity_next"], masks[f"d2_{selection}"])
        )
        result[f"fl_{selection}"] = float(fl(flow, gt_flow, masks[f"fl_{selection}"]))
        result[f"sf_{selection}"] = float(
            sf(disparity, disparity_next, flow, truth["disparity"], truth["disparity_next"], gt_flow,
               masks[f"sf_{selection}"])
        )  # fmt: skip
    return {key: result[key] for key in SCENE_FLOW_METRIC_KEYS}
