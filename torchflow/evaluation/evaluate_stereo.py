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

from torchflow.errors import UserError
from torchflow.evaluation.common import (
    call,
    csv_bytes,
    median,
    nanmean,
    progress_bar,
    resolve_methods,
    say,
    warm_up,
)
from torchflow.evaluation.evaluate import (
    DEFAULT_PAIRS,
    DEFAULT_SIZE,
    evaluation_scenes,
    pair_jobs,
    rendered_pairs,
    score_flow,
)
from torchflow.evaluation.evaluate import OUTPUTS as FLOW_OUTPUTS
from torchflow.evaluation.metrics import (
    DEFAULT_BOUNDARY_RADIUS,
    SCENE_FLOW_METRIC_KEYS,
    SCENE_FLOW_METRICS,
    SELECTIONS,
    d1,
    scene_flow_masks,
    scene_flow_metrics,
    warp_disparity,
)
from torchflow.io.atomic import write_bytes_atomic
from torchflow.methods import get_method, get_stereo_method
from torchflow.scene.presets import KITTI_BASELINE
from torchflow.truth import render_pair

__all__ = [
    "DEFAULT_BASELINE",
    "OUTPUTS",
    "STEREO_TRUTH",
    "evaluate_flow_and_stereo",
    "evaluate_stereo",
    "has_stereo_truth",
    "score_stereo_pairs",
    "stereo_markdown",
    "summarise_stereo",
    "write_stereo_report",
]

DEFAULT_BASELINE = KITTI_BASELINE
STEREO_TRUTH = ("image1", "image2", "image_right1", "image_right2", "disparity", "disparity_next",
                "disparity_valid", "flow", "valid")  # fmt: skip
"""The entries of a pair that stereo scoring needs (render_pair's names)."""
OUTPUTS = tuple(dict.fromkeys((*STEREO_TRUTH, *FLOW_OUTPUTS)))
"""The outputs of a rendered stereo pair: the stereo truth and what a flow method is scored with."""


def has_stereo_truth(pair: dict) -> bool:
    """Whether `pair` holds every entry of `STEREO_TRUTH`."""
    return all(key in pair for key in STEREO_TRUTH)


def _check_baseline(baseline) -> float:
    if isinstance(baseline, bool) or not isinstance(baseline, int | float) or not 0 < baseline < math.inf:
        raise UserError(f"baseline must be a number of metres > 0, got {baseline!r}")
    return float(baseline)


def evaluate_flow_and_stereo(
    flow_methods,
    stereo_methods,
    sequences=None,
    *,
    scenes=None,
    baseline: float = DEFAULT_BASELINE,
    pairs_per_sequence: int = DEFAULT_PAIRS,
    limit: int | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    device=None,
    radius: int = DEFAULT_BOUNDARY_RADIUS,
    progress: bool = True,
) -> tuple[list[dict], list[dict]]:
    """Flow methods scored as `torchflow.evaluation.evaluate.evaluate` scores them, and every (stereo
    method, flow method) as `score_stereo_pairs` does, from one render of each pair of stereo versions
    of the sequences (their left camera is the mono camera: the same images and ground truth) and one
    call of each flow method a pair.

    Args:
        flow_methods: names or `Method`s (at least one).
        stereo_methods: names (`torchflow.methods.get_stereo_method`) or `StereoMethod`s (at least one).
        sequences, scenes, pairs_per_sequence, limit, size, device, radius, progress: as `evaluate`.
        baseline: the stereo rig's baseline in metres (> 0; default KITTI's 0.54); a scene with a stereo
            rig of its own keeps its baseline.

    Returns:
        (flow rows, as `evaluate` returns them; stereo rows, as `score_stereo_pairs` returns them).

    Example:
        >>> flow_rows, stereo_rows = evaluate_flow_and_stereo(["dis"], ["sgbm"], ["S1T1"],
        ...                                                   size=(48, 64))  # doctest: +SKIP
    """
    flow = resolve_methods(flow_methods, get_method)
    stereo = resolve_methods(stereo_methods, get_stereo_method, "stereo_methods", "stereo method")
    scenes = evaluation_scenes(sequences, scenes, size, baseline=_check_baseline(baseline))
    jobs = pair_jobs(scenes, pairs_per_sequence, limit)
    bar = progress_bar(len(jobs) * (len(flow) + len(stereo)), progress)
    warm: set[str] = set()
    flow_rows, stereo_rows = [], []
    try:
        for scene, k, pair in rendered_pairs(jobs, OUTPUTS, device):
            flows = {}
            for method in flow:
                bar.set_postfix_str(f"{scene.name} pair {k} {method.name}")
                if method.name not in warm:
                    warm.add(method.name)
                    warm_up(method, pair)
                row, flows[method.name] = score_flow(method, scene, k, pair, radius)
                flow_rows.append(row)
                if progress and row["error"]:
                    say(bar, row["error"])
                bar.update(1)
            # without a mask render_pair keeps the flow of points hidden at t + 1 (KITTI's flow_occ):
            # ground truth alone, no images and no second raster
            unmasked = render_pair(scene, k, outputs=("flow",), device=device)["flow"]
            truth = {**pair, "flow_all": unmasked}
            stereo_rows += _score_pair(scene.name, k, truth, stereo, flow, flows, bar, progress)
    finally:
        bar.close()
    return flow_rows, stereo_rows


def evaluate_stereo(
    stereo_methods,
    flow_methods=(),
    sequences=None,
    *,
    scenes=None,
    baseline: float = DEFAULT_BASELINE,
    pairs_per_sequence: int = DEFAULT_PAIRS,
    limit: int | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    device=None,
    progress: bool = True,
) -> list[dict]:
    """Score every (stereo method, flow method) on the first pairs of stereo versions of paper sequences
    (or of `scenes`).

    Args:
        stereo_methods: names (`torchflow.methods.get_stereo_method`) or `StereoMethod`s.
        flow_methods: names or `Method`s; empty: D1 only.
        sequences, scenes: as `torchflow.evaluation.evaluate.evaluate` (default `TABLE3_SEQUENCES`).
        baseline: the stereo rig's baseline in metres (> 0; default KITTI's 0.54).
        pairs_per_sequence, limit, size, device, progress: as `torchflow.evaluation.evaluate.evaluate`.

    Returns:
        The rows of `score_stereo_pairs`.

    Example:
        >>> rows = evaluate_stereo(["sgbm"], ["dis"], ["S1T1"], size=(48, 64))  # doctest: +SKIP
        >>> rows[0]["sf_all"]  # doctest: +SKIP
    """
    stereo = resolve_methods(stereo_methods, get_stereo_method, "stereo_methods", "stereo method")
    flow = resolve_methods(flow_methods, get_method, "flow_methods") if len(flow_methods) else []
    scenes = evaluation_scenes(sequences, scenes, size, baseline=_check_baseline(baseline))
    jobs = pair_jobs(scenes, pairs_per_sequence, limit)

    def pairs():
        for scene, k, pair in rendered_pairs(jobs, STEREO_TRUTH + ("mask",), device):
            # without a mask render_pair keeps the flow of points hidden at t + 1: KITTI's flow_occ
            unmasked = render_pair(scene, k, outputs=("flow",), device=device)["flow"]
            yield scene.name, k, {**pair, "flow_all": unmasked}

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
    stereo = resolve_methods(stereo_methods, get_stereo_method, "stereo_methods", "stereo method")
    flow_methods = resolve_methods(flow_methods, get_method, "flow_methods") if len(flow_methods) else []
    meter = progress_bar(None if total is None else total * len(stereo), progress)
    rows = []
    try:
        for sequence, k, pair in pairs:
            flows = {}
            for method in flow_methods:
                meter.set_postfix_str(f"{sequence} pair {k} {method.name}")
                flows[method.name] = call(method, sequence, k, pair["image1"], pair["image2"])
            rows += _score_pair(sequence, k, pair, stereo, flow_methods, flows, meter, progress)
    finally:
        meter.close()
    return rows


def _score_pair(sequence, k, pair, stereo, flow_methods, flows, meter, progress) -> list[dict]:
    """The rows of each stereo method with each flow method (`flows`: name -> its `call` result) on one
    pair; the meter advances once a stereo method."""
    if not has_stereo_truth(pair):
        missing = [key for key in STEREO_TRUTH if key not in pair]
        raise UserError(f"{sequence} pair {k} lacks {', '.join(missing)} for stereo scoring")
    rows = []
    for method in stereo:
        meter.set_postfix_str(f"{sequence} pair {k} {method.name}")
        now = call(method, sequence, k, pair["image1"], pair["image_right1"])
        after = call(method, sequence, k, pair["image2"], pair["image_right2"])
        for flow_method in flow_methods or [None]:
            flow = None if flow_method is None else flows[flow_method.name]
            rows.append(_row(sequence, k, pair, method, now, after, flow_method, flow))
            if progress and rows[-1]["error"]:
                say(meter, rows[-1]["error"])
        meter.update(1)
    return rows


def _row(sequence, k, pair, stereo, now, after, flow_method, flow) -> dict:
    row = {
        "sequence": sequence,
        "pair": k,
        "stereo_method": stereo.name,
        "flow_method": "" if flow_method is None else flow_method.name,
        "stereo_runtime_s": nanmean([now[1], after[1]]) if not (now[2] or after[2]) else math.nan,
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
        entry.update({key: nanmean([r[key] for r in ran]) for key in SCENE_FLOW_METRIC_KEYS})
        for key in ("stereo_runtime_s", "flow_runtime_s"):
            entry[key] = median([r[key] for r in ran])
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
    write_bytes_atomic(out / "stereo.csv", csv_bytes(summarise_stereo(rows)))
    write_bytes_atomic(out / "stereo_pairs.csv", csv_bytes(rows))
    return ["stereo.md", "stereo.csv", "stereo_pairs.csv"]
