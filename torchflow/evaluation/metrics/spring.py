"""Spring's flow metrics: the 1 px outlier rate, WAUC, EPE and Fl over Spring's subsets, against
ground truth at the image resolution or at an integer multiple s of it.

Spring (Mehl, Schmalfuss, Jahedi, Nalivayko & Bruhn, "Spring: A High-Resolution High-Detail Dataset and
Benchmark for Scene Flow, Optical Flow and Stereo", CVPR 2023, and its evaluation code, cv-stuttgart/
springwebsite, springeval/management/commands/evaluation.py) scores a flow per pixel by the least
end-point error over the pixel's 2 × 2 sub-pixel ground-truth flows, and reports over each subset:

- EPE: the mean of that error (px).
- 1px: the percentage of pixels whose error is > 1 px.
- Fl: the percentage whose error is > 3 px and > 5 % of the largest sub-pixel |flow_gt| (KITTI's rule).
- WAUC, the weighted area under the curve of Richter, Hayder & Koltun, "Playing for Benchmarks", ICCV
  2017: WAUC = 100 · Σ_i w_i · a(δ_i) / Σ_i w_i over i = 1 .. 100, with thresholds δ_i = i / 20 px
  (0.05 .. 5 px), weights w_i = 1 - (i - 1) / 100 and a(δ) the fraction of pixels whose error is <= δ.
  Higher is better: 100 when every error is 0, 0 when every error is > 5 px.

Subsets (`SUBSETS`): "total" (every scored pixel), "matched" / "unmatched" (unmatched: the point is
occluded or leaves the image at t + k, or goes behind the camera: mask codes 2, 3, 4 of
`torchflow.truth.flow`), "rigid" / "nonrigid" (an optional (H, W) bool `nonrigid` mask, `render_pair`'s
"nonrigid"; without it every pixel is rigid and "nonrigid" is empty), and the speed buckets "s0_10",
"s10_40", "s40" (the mean |flow_gt| over the pixel's sub-pixels in [0, 10), [10, 40) and >= 40 px, as
Spring and MPI Sintel bucket them). An empty subset gives NaN for each metric, never an error.

Scoring unmatched pixels needs ground truth that carries their motion: `render_pair`'s "flow_all"
(mask codes 0, 2, 3 are finite), where "flow" is NaN on every unmatched pixel. A ground truth of
(2, s·H, s·W) (`torchflow.truth.render_fine_flow`, in coarse pixels) is scored as Spring's 2 × 2: a pixel
counts where all its s² sub-pixel flows are known (as Spring's `np.min` over them, which a NaN makes
NaN). A prediction that is NaN or ±inf at a scored pixel is an error of +inf, as in
`torchflow.evaluation.metrics.flow`.
"""

from __future__ import annotations

import math

import torch

from torchflow.errors import UserError
from torchflow.evaluation.metrics.flow import FL_ABSOLUTE_PX, FL_RELATIVE, batched_flow
from torchflow.truth.flow import MASK_BEHIND, MASK_LEAVES, MASK_OCCLUDED

__all__ = [
    "ONE_PX",
    "SPEED_BUCKETS",
    "SPRING_METRICS",
    "SPRING_METRIC_KEYS",
    "SUBSETS",
    "SUBSET_LABELS",
    "UNMATCHED_CODES",
    "WAUC_THRESHOLDS",
    "WAUC_WEIGHTS",
    "outliers_1px",
    "spring_metrics",
    "spring_subsets",
    "subpixel_error_map",
    "wauc",
]

ONE_PX = 1.0
"""Spring's outlier threshold: end-point error > 1 px."""
WAUC_THRESHOLDS = tuple(i / 20 for i in range(1, 101))
"""δ_i = i / 20 px, i = 1 .. 100 (Richter et al. 2017)."""
WAUC_WEIGHTS = tuple(1 - (i - 1) / 100 for i in range(1, 101))
"""w_i = 1 - (i - 1) / 100, i = 1 .. 100 (Richter et al. 2017)."""
UNMATCHED_CODES = (MASK_LEAVES, MASK_OCCLUDED, MASK_BEHIND)
"""Mask codes of the unmatched pixels: leaves the image, occluded, behind the camera at t + k."""
SPEED_BUCKETS = {"s0_10": (0.0, 10.0), "s10_40": (10.0, 40.0), "s40": (40.0, math.inf)}
"""Speed subset -> [low, high) of the ground truth's |flow| in pixels."""
SUBSETS = ("total", "matched", "unmatched", "rigid", "nonrigid", *SPEED_BUCKETS)
"""Spring's subsets, in its order."""
SUBSET_LABELS = {"total": "total", "matched": "matched", "unmatched": "unmatched", "rigid": "rigid",
                 "nonrigid": "non-rigid", "s0_10": "s0-10", "s10_40": "s10-40", "s40": "s40+"}  # fmt: skip
"""Subset -> its name in tables."""
SPRING_METRICS = ("epe", "outliers_1px", "fl_all", "wauc")
"""The metrics of each subset."""
SPRING_METRIC_KEYS = tuple(
    [f"{metric}_{subset}" for subset in SUBSETS for metric in SPRING_METRICS]
    + [f"fraction_{subset}" for subset in SUBSETS[1:]]
)
"""The keys of `spring_metrics`' result, in its order."""


def _scale(pred: torch.Tensor, gt: torch.Tensor) -> int:
    """s where gt is (B, 2, s·H, s·W) for pred (B, 2, H, W)."""
    (batch, _, height, width), (gt_batch, _, gt_height, gt_width) = pred.shape, gt.shape
    scale = gt_height // height
    if gt_batch != batch or scale < 1 or gt_height != scale * height or gt_width != scale * width:
        raise UserError(
            f"gt must be pred's shape {tuple(pred.shape)} or (.., 2, s·H, s·W) for an int s >= 1, "
            f"got {tuple(gt.shape)}"
        )
    return scale


def _subpixel(pred: torch.Tensor, gt: torch.Tensor):
    """(error, |gt| largest, |gt| mean), each (B, H, W) float64, over each pixel's s² sub-pixel flows."""
    pred, gt = batched_flow(pred, "pred"), batched_flow(gt, "gt")
    scale = _scale(pred, gt)
    u, v = pred.to(torch.float64).unbind(1)
    error = largest = total = known = None
    for a in range(scale):  # one (B, H, W) pass per sub-pixel: s² of them, contiguous
        for b in range(scale):
            sub_u, sub_v = gt[:, :, a::scale, b::scale].to(torch.float64).unbind(1)
            sub_error, sub_speed = torch.hypot(sub_u - u, sub_v - v), torch.hypot(sub_u, sub_v)
            sub_known = torch.isfinite(sub_u) & torch.isfinite(sub_v)
            if error is None:
                error, largest, total, known = sub_error, sub_speed, sub_speed.clone(), sub_known
            else:
                error, largest = torch.minimum(error, sub_error), torch.maximum(largest, sub_speed)
                total, known = total.add_(sub_speed), known.logical_and_(sub_known)
    error = error.masked_fill(~torch.isfinite(pred).all(1), math.inf).masked_fill(~known, math.nan)
    return error, largest, total / scale**2


def subpixel_error_map(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """(B, H, W) float64 end-point error per pixel, the least over the pixel's s² sub-pixel ground truths
    (Spring's rule; s = 1: the plain end-point error); +inf where pred is not finite, NaN where a
    sub-pixel gt is not.

    Args:
        pred: (2, H, W) or (B, 2, H, W) flow in pixels.
        gt: (2, s·H, s·W) or (B, 2, s·H, s·W), s an int >= 1, in pred's pixels
            (`torchflow.truth.render_fine_flow`).
    """
    return _subpixel(pred, gt)[0]


def _selection(valid, error: torch.Tensor, name: str = "valid") -> torch.Tensor:
    select = ~torch.isnan(error)
    if valid is None:
        return select
    valid = valid[None] if valid.dim() == 2 else valid
    if valid.shape != select.shape:
        raise UserError(
            f"{name} must be (H, W) or (B, H, W) matching pred's pixels {tuple(select.shape)}, "
            f"got {tuple(valid.shape)}"
        )
    return select & valid.to(dtype=torch.bool, device=error.device)


def _mean(values: torch.Tensor, select: torch.Tensor) -> float:
    """The mean of `values` over `select`, NaN when it is empty (values elsewhere never leak in)."""
    count = int(select.sum())
    return math.nan if count == 0 else float(torch.where(select, values, 0.0).sum() / count)


def _percent(outlier: torch.Tensor) -> torch.Tensor:
    """100 where `outlier`, else 0, in float64 (so that a mean over millions of pixels stays exact)."""
    return outlier.to(torch.float64) * 100.0


def _wauc_map(error: torch.Tensor) -> torch.Tensor:
    """Each pixel's share of the WAUC: 100 · Σ w_i over the δ_i >= its error, / Σ w_i (0 past 5 px)."""
    thresholds = torch.tensor(WAUC_THRESHOLDS, dtype=torch.float64, device=error.device)
    weights = torch.tensor((*WAUC_WEIGHTS, 0.0), dtype=torch.float64, device=error.device)
    tail = weights.flip(0).cumsum(0).flip(0)  # tail[j] = w_j + ... + w_100 (0-based), tail[100] = 0
    first = torch.bucketize(error.nan_to_num(math.inf), thresholds)  # error <= δ_i exactly for i >= first
    return 100.0 * tail.index_select(0, first.view(-1)).view(error.shape) / tail[0]


def outliers_1px(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor | None = None) -> float:
    """Percentage of pixels whose end-point error is > 1 px (Spring's "1px"; Mehl et al., CVPR 2023).

    Args:
        pred: (2, H, W) or (B, 2, H, W) flow.
        gt: pred's shape, or (.., 2, s·H, s·W): the error is then the least over each pixel's s²
            (`subpixel_error_map`).
        valid: (H, W) or (B, H, W) bool, or None for every pixel whose gt is known.

    Returns:
        Percent in [0, 100]; NaN when no pixel is selected.

    Example:
        >>> outliers_1px(torch.zeros(2, 1, 2), torch.tensor([[[0.5, 2.0]], [[0.0, 0.0]]]))
        50.0
    """
    error = subpixel_error_map(pred, gt)
    return _mean(_percent(error > ONE_PX), _selection(valid, error))


def wauc(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor | None = None) -> float:
    """Weighted area under the curve of the fraction of pixels within δ px, δ_i = i / 20, weights
    1 - (i - 1) / 100, i = 1 .. 100 (Richter, Hayder & Koltun, "Playing for Benchmarks", ICCV 2017; as
    Spring reports it). Args as `outliers_1px`.

    Returns:
        Percent in [0, 100], higher is better; NaN when no pixel is selected.

    Example:
        >>> wauc(torch.zeros(2, 1, 1), torch.zeros(2, 1, 1))
        100.0
    """
    error = subpixel_error_map(pred, gt)
    return _mean(_wauc_map(error), _selection(valid, error))


def spring_subsets(select: torch.Tensor, mask=None, nonrigid=None, speed=None) -> dict[str, torch.Tensor]:
    """The pixels of each subset of `SUBSETS`, each within `select`.

    Args:
        select: (B, H, W) bool, the scored pixels ("total").
        mask: (H, W) or (B, H, W) uint8 mask codes, or None: every pixel matched.
        nonrigid: (H, W) or (B, H, W) bool, or None: every pixel rigid.
        speed: (B, H, W) |flow_gt| in px, or None: the speed buckets empty.
    """
    empty = torch.zeros_like(select)
    unmatched = empty
    if mask is not None:
        codes = _shaped(mask, select, "mask")
        unmatched = torch.isin(codes, torch.tensor(UNMATCHED_CODES, dtype=codes.dtype, device=codes.device))
    moving = empty if nonrigid is None else _shaped(nonrigid, select, "nonrigid").to(torch.bool)
    subsets = {
        "total": select,
        "matched": select & ~unmatched,
        "unmatched": select & unmatched,
        "rigid": select & ~moving,
        "nonrigid": select & moving,
    }
    for name, (low, high) in SPEED_BUCKETS.items():
        subsets[name] = empty if speed is None else select & (speed >= low) & (speed < high)
    return subsets


def _shaped(values: torch.Tensor, select: torch.Tensor, name: str) -> torch.Tensor:
    values = values[None] if values.dim() == 2 else values
    if values.shape != select.shape:
        raise UserError(
            f"{name} must be (H, W) or (B, H, W) matching pred's pixels {tuple(select.shape)}, "
            f"got {tuple(values.shape)}"
        )
    return values.to(select.device)


def spring_metrics(
    pred: torch.Tensor,
    gt: torch.Tensor,
    valid: torch.Tensor | None = None,
    mask: torch.Tensor | None = None,
    nonrigid: torch.Tensor | None = None,
) -> dict[str, float]:
    """EPE, 1px, Fl and WAUC over each of Spring's subsets (module docstring).

    Args:
        pred: (2, H, W) or (B, 2, H, W) flow in pixels.
        gt: pred's shape, or (.., 2, s·H, s·W) sub-pixel ground truth in pred's pixels; the true motion
            of unmatched pixels too for the "unmatched" subset (`render_pair`'s "flow_all").
        valid: (H, W) or (B, H, W) bool of the pixels to score, or None: every pixel whose gt is known.
        mask: (H, W) or (B, H, W) uint8 mask codes of `render_pair` for matched / unmatched; None: every
            scored pixel is matched.
        nonrigid: (H, W) or (B, H, W) bool, True on non-rigidly moving surfaces; None: all rigid.

    Returns:
        {"epe_total", "outliers_1px_total", "fl_all_total", "wauc_total", "epe_matched", ...,
        "fraction_matched", ...} (`SPRING_METRIC_KEYS`): Python floats; EPE in px, the others in percent;
        NaN where a subset is empty. "fraction_<subset>" is the subset's share of "total".

    Example:
        >>> pair = render_pair(scene, 0, outputs=("flow_all", "mask"))  # doctest: +SKIP
        >>> metrics = spring_metrics(flow, pair["flow_all"], mask=pair["mask"])  # doctest: +SKIP
        >>> metrics["outliers_1px_unmatched"]  # doctest: +SKIP
    """
    error, largest, speed = _subpixel(pred, gt)
    select = _selection(valid, error)
    per_pixel = {  # each metric is the mean over a subset of one map, made once
        "epe": error,
        "outliers_1px": _percent(error > ONE_PX),
        "fl_all": _percent((error > FL_ABSOLUTE_PX) & (error > FL_RELATIVE * largest)),
        "wauc": _wauc_map(error),
    }
    total = int(select.sum())
    result: dict[str, float] = {}
    fractions = {}
    for name, subset in spring_subsets(select, mask, nonrigid, speed).items():
        result.update({f"{metric}_{name}": _mean(values, subset) for metric, values in per_pixel.items()})
        if name != "total":
            fractions[f"fraction_{name}"] = math.nan if total == 0 else int(subset.sum()) / total
    return {**result, **fractions}
