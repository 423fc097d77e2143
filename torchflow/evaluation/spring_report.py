"""Spring's metrics in the evaluations: the 1 px outlier rate and WAUC beside EPE, AAE and Fl-all, and
EPE, 1px, Fl and WAUC over Spring's subsets (`torchflow.evaluation.metrics.spring`), per pair and per
method, as spring.md and spring.csv.

A pair's "outliers_1px" and "wauc" are over its valid pixels against "flow", the pixels and ground truth
of EPE, AAE and Fl-all. Its subset columns (`SPRING_METRIC_KEYS`) are Spring's: "total" is every
pixel whose ground truth is known, matched and unmatched alike, scored against a ground truth that
carries the motion of unmatched points (`render_pair`'s "flow_all", or `render_fine_flow`'s at s × the
resolution); "matched" is then the valid pixels again. Where only "flow" over "valid" is known (a folder
of files), every scored pixel is matched and the "unmatched" columns are NaN. "rigid" and "nonrigid" split
the pixels by `render_pair`'s "nonrigid" (the visible surface deforms) where the pairs carry it; without
it (a scene in which nothing deforms, a folder of files) every pixel is rigid and "nonrigid" is NaN.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

from torchflow.evaluation.common import csv_bytes, nanmean
from torchflow.evaluation.metrics.spring import (
    SPRING_METRIC_KEYS,
    SUBSET_LABELS,
    SUBSETS,
    outliers_1px,
    spring_metrics,
    wauc,
)
from torchflow.io.atomic import write_bytes_atomic

__all__ = ["SPRING_KEYS", "spring_markdown", "spring_scores", "spring_summary", "write_spring_report"]

SPRING_KEYS = ("outliers_1px", "wauc", *SPRING_METRIC_KEYS)
"""The keys `spring_scores` adds to an evaluation's row."""
_MAIN = (("epe", "EPE"), ("aae", "AAE"), ("fl_all", "Fl-all"), ("outliers_1px", "1px"), ("wauc", "WAUC"))


def spring_scores(
    flow: torch.Tensor,
    gt: torch.Tensor,
    valid: torch.Tensor,
    *,
    gt_all: torch.Tensor | None = None,
    mask: torch.Tensor | None = None,
    nonrigid: torch.Tensor | None = None,
) -> dict[str, float]:
    """A pair's `SPRING_KEYS` (module docstring).

    Args:
        flow: (2, H, W) the method's flow.
        gt, valid: (2, H, W) ground truth and (H, W) bool pixels of EPE, AAE and Fl-all.
        gt_all: (2, H, W) or (2, s·H, s·W) ground truth with the motion of unmatched points (NaN where
            unknown: "flow_all", `render_fine_flow`), or None: `gt` over `valid` for the subsets too.
        mask: (H, W) uint8 mask codes for matched / unmatched, or None.
        nonrigid: (H, W) bool non-rigid pixels, or None.
    """
    row = {"outliers_1px": outliers_1px(flow, gt, valid), "wauc": wauc(flow, gt, valid)}
    subset_valid = valid if gt_all is None else None
    row.update(spring_metrics(flow, gt if gt_all is None else gt_all, subset_valid, mask, nonrigid))
    return row


def spring_summary(rows: list[dict]) -> list[dict]:
    """Per method: "pairs" that ran and the mean over them (NaN-aware) of EPE, AAE, Fl-all and every
    key of `SPRING_KEYS`."""
    groups: dict[str, list[dict]] = {}
    for row in rows:
        groups.setdefault(row["method"], []).append(row)
    summary = []
    for method, group in groups.items():
        ran = [r for r in group if not r["error"]]
        entry = {"method": method, "pairs": len(ran)}
        entry.update({key: nanmean([r[key] for r in ran]) for key in ("epe", "aae", "fl_all", *SPRING_KEYS)})
        summary.append(entry)
    return summary


def _cell(value: float, digits: int) -> str:
    return "–" if math.isnan(value) else f"{value:.{digits}f}"


def spring_markdown(rows: list[dict], what: str) -> str:
    """spring.md: the main metrics per method, then each method's subset table; `what` names the pairs."""
    summary = spring_summary(rows)
    deforming = any(entry["fraction_nonrigid"] > 0 for entry in summary)  # NaN compares False
    nonrigid = (
        "non-rigid = the pixels whose visible surface deforms (`nonrigid`)"
        if deforming
        else "non-rigid is empty while no output marks non-rigid surfaces"
    )
    lines = [
        "# Spring's metrics: 1px outliers, WAUC and subsets",
        "",
        f"{what}. Each value is the mean over the pairs that ran. EPE (px), AAE (degrees), Fl-all (%), 1px "
        "(% of pixels with EPE > 1 px) and WAUC (%, higher is better; Richter et al., ICCV 2017) over the "
        "valid pixels:",
        "",
        "| method | " + " | ".join(label for _, label in _MAIN) + " | pairs |",
        "| --- | " + " | ".join("---" for _ in _MAIN) + " | --- |",
    ]
    for entry in summary:
        cells = [_cell(entry[key], 4 if key in ("epe", "aae") else 2) for key, _ in _MAIN]
        lines.append(f"| {entry['method']} | " + " | ".join(cells) + f" | {entry['pairs']} |")
    lines += [
        "",
        "Spring's subsets (Mehl et al., CVPR 2023): total = every pixel whose true motion is known "
        f"(matched and unmatched); unmatched = occluded or leaving the image at t + 1; {nonrigid}; s0-10, "
        "s10-40, s40+ = |flow_gt| in px. Share: of total. – : an empty subset.",
        "",
        "| method | subset | EPE | 1px | Fl | WAUC | share |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for entry in summary:
        for subset in SUBSETS:
            metrics = ("epe", "outliers_1px", "fl_all", "wauc")
            cells = [_cell(entry[f"{metric}_{subset}"], 4 if metric == "epe" else 2) for metric in metrics]
            share = "1" if subset == "total" else _cell(entry[f"fraction_{subset}"], 3)
            cells = [entry["method"], SUBSET_LABELS[subset], *cells, share]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_spring_report(rows: list[dict], out, what: str) -> list[str]:
    """Write spring.md and spring.csv (`spring_summary`) to folder `out` (which exists); the names."""
    out = Path(out)
    write_bytes_atomic(out / "spring.md", spring_markdown(rows, what).encode())
    write_bytes_atomic(out / "spring.csv", csv_bytes(spring_summary(rows)))
    return ["spring.md", "spring.csv"]
