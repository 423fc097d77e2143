"""Evaluating stereo methods with flow methods as scene flow: KITTI 2015's D1, D2, Fl and SF tables.

Each stereo method (`torchflow.methods.stereo_registry`) runs on the left and right images of frames t and
t + 1 of a pair; each flow method (`torchflow.methods`) on the left images. A (stereo, flow) combination
is scored as one scene-flow method: D1 from the disparity of t, D2 from the disparity of t + 1 sampled at
pixel + the method's flow (`torchflow.evaluation.metrics.warp_disparity`), Fl from the flow, SF
from all three (`scene_flow_metrics`, over KITTI's "all" and "noc" pixels as `scene_flow_masks` forms
them). Without flow methods only D1 is scored.

`evaluate_stereo` renders stereo versions of the paper's sequences (`paper_sequence(name,
baseline=...)`); `score_stereo_pairs` scores any iterable of pairs that hold the stereo truth (a
`FlowFolderDataset` whose folder has it, for one). A method that raises fails on that pair only, as in
`torchflow.evaluation.evaluate`. Rates in the tables are the mean over pairs of each pair's rate (KITTI's
devkit pools the pixels of all images instead).
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

from torchflow.errors import UserError
from torchflow.evaluation.evaluate import (
    DEFAULT_PAIRS,
    DEFAULT_SIZE,
    TABLE3_SEQUENCES,
    _check_size,
    _csv,
    _failure,
    _median,
    _nanmean,
    _progress,
    _say,
    _timed,
)
from torchflow.evaluation.metrics import (
    SCENE_FLOW_METRIC_KEYS,
    SCENE_FLOW_METRICS,
    SELECTIONS,
    d1,
    scene_flow_masks,
    scene_flow_metrics,
    warp_disparity,
)
from torchflow.io.atomic import write_bytes_atomic
from torchflow.methods import Method, StereoMethod, get_method, get_stereo_method
from torchflow.scene.presets import KITTI_BASELINE, paper_sequence
from torchflow.truth import render_sequence

DEFAULT_BASELINE = KITTI_BASELINE
STEREO_TRUTH = ("image1", "image2", "image_right1", "image_right2", "disparity", "disparity_next",
                "disparity_valid", "flow", "valid")  # fmt: skip
"""The entries of a pair that stereo scoring needs (render_pair's names)."""
OUTPUTS = (*STEREO_TRUTH, "mask")


def resolve_methods(names, lookup, kind: str) -> list:
    """`names` as methods (`lookup` of each name; methods as they are), or a UserError naming one whose
    modules are missing."""
    resolved = [n if isinstance(n, Method | StereoMethod) else lookup(n) for n in names]
    for method in resolved:
        missing = method.missing()
        if missing:
            raise UserError(f'{kind} {method.name!r} needs {", ".join(missing)}: pip install -e ".[eval]"')
    return resolved


def has_stereo_truth(pair: dict) -> bool:
    """Whether `pair` holds every entry of `STEREO_TRUTH`."""
    return all(key in pair for key in STEREO_TRUTH)


def evaluate_stereo(
    stereo_methods,
    flow_methods=(),
    sequences=TABLE3_SEQUENCES,
    *,
    baseline: float = DEFAULT_BASELINE,
    pairs_per_sequence: int = DEFAULT_PAIRS,
    limit: int | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    device=None,
    progress: bool = True,
) -> list[dict]:
    """Score every (stereo method, flow method) on the first pairs of stereo versions of paper sequences.

    Args:
        stereo_methods: names (`torchflow.methods.get_stereo_method`) or `StereoMethod`s.
        flow_methods: names or `Method`s; empty: D1 only.
        sequences: paper sequence names.
        baseline: the stereo rig's baseline in metres (> 0; default KITTI's 0.54).
        pairs_per_sequence, limit, size, device, progress: as `torchflow.evaluation.evaluate.evaluate`.

    Returns:
        The rows of `score_stereo_pairs`.

    Example:
        >>> rows = evaluate_stereo(["sgbm"], ["dis"], ["S1T1"], size=(48, 64))  # doctest: +SKIP
        >>> rows[0]["sf_all"]  # doctest: +SKIP
    """
    stereo, flow = (
        resolve_methods(stereo_methods, get_stereo_method, "stereo method"),
        resolve_methods(flow_methods, get_method, "method"),
    )
    if isinstance(baseline, bool) or not isinstance(baseline, int | float) or not baseline > 0:
        raise UserError(f"baseline must be a number of metres > 0, got {baseline!r}")
    if pairs_per_sequence < 1:
        raise UserError(f"pairs_per_sequence must be >= 1, got {pairs_per_sequence}")
    height, width = _check_size(size)
    scenes = [
        paper_sequence(name, size=(height, width), baseline=float(baseline)) for name in sequences
    ]
    jobs = [(scene, k) for scene in scenes for k in range(min(pairs_per_sequence, scene.num_frames - 1))]
    jobs = jobs if limit is None else jobs[:limit]

    def pairs():
        for scene in scenes:
            frames = [k for s, k in jobs if s is scene]
            with_mask = render_sequence(scene, frames, outputs=OUTPUTS, device=device)
            # without a mask render_pair keeps the flow of points hidden at t + 1: KITTI's flow_occ
            without_mask = render_sequence(scene, frames, outputs=("flow",), device=device)
            for (k, pair), (_, unmasked) in zip(with_mask, without_mask, strict=True):
                yield scene.name, k, {**pair, "flow_all": unmasked["flow"]}

    return score_stereo_pairs(pairs(), stereo, flow, total=len(jobs), progress=progress)


def score_stereo_pairs(pairs, stereo_methods, flow_methods=(), *, total=None, progress: bool = True):
    """Score stereo and flow methods on `pairs`, an iterable of (sequence, pair number, pair dict) whose
    dicts hold `STEREO_TRUTH` (and optionally "flow_all", `scene_flow_masks`).

    Returns:
        One dict per (pair, stereo method, flow method): "sequence", "pair", "stereo_method",
        "flow_method" ("" when no flow method is given), "stereo_runtime_s" (mean of the calls on t and
        t + 1), "flow_runtime_s", every key of `SCENE_FLOW_METRIC_KEYS` (percent; NaN where not computed)
        and "error" ("" when both methods ran, else the lines naming what failed).
    """
    stereo = resolve_methods(stereo_methods, get_stereo_method, "stereo method")
    flow_methods = resolve_methods(flow_methods, get_method, "method")
    meter = _progress(total, progress)
    rows = []
    try:
        for sequence, k, pair in pairs:
            if not has_stereo_truth(pair):
                missing = [key for key in STEREO_TRUTH if key not in pair]
                raise UserError(f"{sequence} pair {k} lacks {', '.join(missing)} for stereo scoring")
            flows = {}
            for method in flow_methods:
                meter.set_postfix_str(f"{sequence} pair {k} {method.name}")
                flows[method.name] = _call(method, sequence, k, pair["image1"], pair["image2"])
            for method in stereo:
                meter.set_postfix_str(f"{sequence} pair {k} {method.name}")
                now = _call(method, sequence, k, pair["image1"], pair["image_right1"])
                after = _call(method, sequence, k, pair["image2"], pair["image_right2"])
                for flow_method in flow_methods or [None]:
                    flow = None if flow_method is None else flows[flow_method.name]
                    rows.append(_row(sequence, k, pair, method, now, after, flow_method, flow))
                    if progress and rows[-1]["error"]:
                        _say(meter, rows[-1]["error"])
            meter.update(1)
    finally:
        meter.close()
    return rows


def _call(method, sequence: str, k: int, first: torch.Tensor, second: torch.Tensor):
    """(result, seconds, "") or (None, NaN, the failure line)."""
    try:
        result, seconds = _timed(method, first, second)
    except Exception as error:
        return None, math.nan, _failure(method, sequence, k, error)
    return result, seconds, ""


def _row(sequence, k, pair, stereo, now, after, flow_method, flow) -> dict:
    row = {
        "sequence": sequence,
        "pair": k,
        "stereo_method": stereo.name,
        "flow_method": "" if flow_method is None else flow_method.name,
        "stereo_runtime_s": _nanmean([now[1], after[1]]) if not (now[2] or after[2]) else math.nan,
        "flow_runtime_s": math.nan if flow is None else flow[1],
        **dict.fromkeys(SCENE_FLOW_METRIC_KEYS, math.nan),
    }
    errors = [line for line in (now[2], after[2], "" if flow is None else flow[2]) if line]
    if now[0] is not None:
        masks = scene_flow_masks(pair)
        for selection in ("all", "noc"):
            row[f"d1_{selection}"] = float(d1(now[0], pair["disparity"], masks[f"d1_{selection}"]))
    if not errors and flow is not None:
        row.update(scene_flow_metrics(now[0], warp_disparity(after[0], flow[0]), flow[0], pair))
    return {**row, "error": "; ".join(dict.fromkeys(errors))}


def summarise_stereo(rows: list[dict]) -> list[dict]:
    """Per (stereo method, flow method): "pairs" that ran, "failed_pairs", the mean over the pairs that ran
    of every rate (NaN-aware) and the median run times."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        groups.setdefault((row["stereo_method"], row["flow_method"]), []).append(row)
    summary = []
    for (stereo, flow), group in groups.items():
        ran = [r for r in group if not r["error"]]
        entry = {
            "stereo_method": stereo,
            "flow_method": flow,
            "pairs": len(ran),
            "failed_pairs": len(group) - len(ran),
        }
        entry.update({key: _nanmean([r[key] for r in ran]) for key in SCENE_FLOW_METRIC_KEYS})
        for key in ("stereo_runtime_s", "flow_runtime_s"):
            entry[key] = _median([r[key] for r in ran])
        summary.append(entry)
    return summary


def stereo_markdown(rows: list[dict], description: str) -> str:
    """The D1/D2/Fl/SF table as Markdown; `description` says what was rendered or read."""
    names = {"d1": "D1", "d2": "D2", "fl": "Fl", "sf": "SF"}
    header = ["stereo", "flow", *(f"{names[m]}-{s}" for m in SCENE_FLOW_METRICS for s in SELECTIONS)]
    header += ["stereo s/frame", "flow s/pair"]
    lines = [
        "# KITTI 2015 scene-flow outliers (%): D1, D2, Fl, SF",
        "",
        f"{description}. An outlier has an error > 3 px and > 5 % of the true value; SF: an outlier of any "
        "of D1, D2, Fl. all: every pixel with ground truth (KITTI's occ); noc: the pixels seen by the right "
        "camera and at t + 1. Each rate is the mean over the pairs of the pair's rate; a pixel without a "
        "match (NaN or negative disparity) is an outlier. D2 samples the stereo method's disparity of "
        "t + 1 at pixel + the flow method's flow.",
        "",
        "| " + " | ".join(header) + " |",
        "| " + " | ".join("---" for _ in header) + " |",
    ]
    for entry in summarise_stereo(rows):
        cells = [entry["stereo_method"], entry["flow_method"] or "–"]
        cells += ["–" if math.isnan(entry[key]) else f"{entry[key]:.2f}" for key in SCENE_FLOW_METRIC_KEYS]
        cells += [
            "–" if math.isnan(entry[key]) else f"{entry[key]:.3f}"
            for key in ("stereo_runtime_s", "flow_runtime_s")
        ]
        lines.append("| " + " | ".join(cells) + " |")
    failures = list(dict.fromkeys(row["error"] for row in rows if row["error"]))
    if failures:
        lines += ["", "Failed runs (every other result stands):", "", *(f"- {line}" for line in failures)]
    return "\n".join(lines) + "\n"


def write_stereo_report(rows: list[dict], out, description: str) -> list[str]:
    """Write stereo.md, stereo.csv (per stereo and flow method) and stereo_pairs.csv to folder `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(out / "stereo.md", stereo_markdown(rows, description).encode())
    write_bytes_atomic(out / "stereo.csv", _csv(summarise_stereo(rows)))
    write_bytes_atomic(out / "stereo_pairs.csv", _csv(rows))
    return ["stereo.md", "stereo.csv", "stereo_pairs.csv"]
