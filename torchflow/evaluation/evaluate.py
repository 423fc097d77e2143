"""Evaluating flow methods on the paper's sequences: the paper's Table 3 (AAE and EPE per method on S1T1,
S4T4, complex-S1T1 and complex-S4T4) beside the paper's own values, and every metric over speed × texture
× plain/complex with run time.

`evaluate` renders the first pairs of each sequence in frame order with `torchflow.render_sequence`
(flow, mask, valid, both images, object ids; each frame once, every pair bit-identical to `render_pair`),
runs every method on each pair, times each call (after one untimed warm-up call per method on a small
image, so that library loading and first-call set-up are not counted), and scores the flow over the valid
mask with `torchflow.evaluation.metrics.flow_metrics` (moving objects = the scene objects whose
trajectory moves), and with Spring's metrics (`torchflow.evaluation.spring_report`: 1px and WAUC, and
its subsets against "flow_all", or against s × s sub-pixel flows with `truth_scale`; a scene with a
deforming object also renders "nonrigid", which splits the rigid and non-rigid subsets). A method that
raises (including a wrong signature, a None or a flow of the wrong shape) fails on that pair only: its
row records the error and the run goes on. `write_report` writes table3.md, table3.csv, grid.csv,
pairs.csv, spring.md, spring.csv and, when matplotlib is importable, error_vs_speed.png,
error_vs_texture.png and error_vs_runtime.png.

The paper's values (`PAPER_TABLE3`) are from Onkarappa & Sappa, "Synthetic sequences and ground-truth
flow field generation for algorithm validation", Multimedia Tools and Applications 2015,
doi:10.1007/s11042-013-1771-7, Table 3: its methods' authors' code on its Maya renders at 640x480, for
two pairs of each sequence that the paper does not name.
"""

from __future__ import annotations

import datetime
import math
import os
from pathlib import Path

from torchflow.arguments import PAPER_SIZE, check_size, is_int
from torchflow.errors import UserError
from torchflow.evaluation.common import (
    call,
    csv_bytes,
    machine,
    median,
    moving_ids,
    nanmean,
    progress_bar,
    resolve_methods,
    say,
    warm_up,
)
from torchflow.evaluation.metrics import DEFAULT_BOUNDARY_RADIUS, FLOW_METRIC_KEYS, flow_metrics
from torchflow.evaluation.spring_report import SPRING_KEYS, spring_scores, write_spring_report
from torchflow.io.atomic import write_bytes_atomic
from torchflow.methods import get_method
from torchflow.scene.presets import PAPER_SEQUENCES, paper_sequence
from torchflow.truth import render_fine_flow, render_sequence

__all__ = [
    "BYTES_PER_PIXEL",
    "DEFAULT_PAIRS",
    "DEFAULT_SIZE",
    "MIN_SIZE",
    "OUTPUTS",
    "PAPER_CITATION",
    "PAPER_TABLE3",
    "PRESETS",
    "TABLE3_SEQUENCES",
    "evaluate",
    "evaluation_scenes",
    "pair_jobs",
    "rendered_pairs",
    "score_flow",
    "summarise",
    "table3",
    "table3_markdown",
    "write_report",
]

PRESETS = {"paper": PAPER_SEQUENCES}
TABLE3_SEQUENCES = ("S1T1", "S4T4", "complex-S1T1", "complex-S4T4")
PAPER_TABLE3 = {  # (AAE, EPE) on S1T1, S4T4, complex-S1T1, complex-S4T4 (TABLE3_SEQUENCES' order)
    "TV-L1": ((3.3133, 0.2442), (1.4535, 0.2746), (3.8310, 0.1625), (2.0844, 0.5386)),
    "Classic+NL-Fast": ((1.9884, 0.0841), (0.9879, 0.1261), (2.6277, 0.1185), (1.5853, 0.1352)),
    "PolarOF": ((2.4817, 0.1014), (1.1579, 0.1402), (3.6925, 0.1544), (1.7304, 0.1374)),
    "MDP-Flow2": ((1.9697, 0.0888), (0.7870, 0.1292), (2.5182, 0.1206), (1.3722, 0.1403)),
}
"""The paper's Table 3: method -> (AAE in degrees, EPE in pixels) per sequence, on its Maya renders."""
PAPER_CITATION = (
    "Onkarappa & Sappa, Synthetic sequences and ground-truth flow field generation for algorithm "
    "validation, Multimedia Tools and Applications 2015, doi:10.1007/s11042-013-1771-7"
)
DEFAULT_SIZE = PAPER_SIZE
"""(H, W) of the rendered frames: the paper's."""
DEFAULT_PAIRS = 2
"""Pairs per sequence: the paper's Table 3 is over two pairs per sequence."""
MIN_SIZE = 8
"""The smallest height and width the methods are run at."""
BYTES_PER_PIXEL = 512
"""Working memory of an evaluation per pixel of a frame: measured as the peak RSS growth of
`evaluate` with the four default methods on one complex-S4T4 pair, ~350 bytes a pixel between 320x240
and 640x480 (one thread, 2026-12-25), rounded up for the stereo pairs' right images and methods."""
OUTPUTS = ("flow", "mask", "valid", "flow_all", "image1", "image2", "object_id")
"""The outputs of `render_sequence` a flow method is scored with (and "nonrigid" where a scene deforms)."""


def evaluation_scenes(sequences, scenes, size, *, baseline: float | None = None) -> list:
    """The scenes an evaluation renders: the paper `sequences` at `size` (H, W), or `scenes`.

    Args:
        sequences: paper sequence names, or None for `TABLE3_SEQUENCES` (unless `scenes` is given).
        scenes: None, or Scenes and scene files (paths, read by `torchflow.scene.load_scene`), each
            rendered at its own camera's size.
        size: (H, W) of the paper sequences.
        baseline: None for mono scenes; else the stereo baseline in metres of the paper sequences and of
            every given scene without a stereo rig of its own.

    Raises:
        UserError: both `sequences` and `scenes` given; an empty list; a size whose working memory
            (`BYTES_PER_PIXEL`) does not fit in the memory available.
    """
    if scenes is None:
        names = TABLE3_SEQUENCES if sequences is None else sequences
        if isinstance(names, str) or not len(names):
            raise UserError(f"sequences must be a non-empty sequence of paper sequence names, got {names!r}")
        height, width = check_size(size, minimum=MIN_SIZE, bytes_per_pixel=BYTES_PER_PIXEL)
        return [paper_sequence(name, size=(height, width), baseline=baseline) for name in names]
    if sequences is not None:
        raise UserError("give sequences (paper sequences) or scenes (Scenes or scene files), not both")
    from torchflow.scene.loading.scene_files import load_scene

    if isinstance(scenes, str | os.PathLike) or not len(scenes):
        raise UserError(f"scenes must be a non-empty list of Scenes or scene file paths, got {scenes!r}")
    loaded = [load_scene(s) if isinstance(s, str | os.PathLike) else s for s in scenes]
    for scene in loaded:
        check_size(scene.intrinsics.size, f"the size of scene {scene.name!r}", minimum=MIN_SIZE,
                   bytes_per_pixel=BYTES_PER_PIXEL)  # fmt: skip
    if baseline is not None:
        loaded = [scene if scene.baseline else scene.with_baseline(baseline) for scene in loaded]
    return loaded


def pair_jobs(scenes, pairs_per_sequence, limit) -> list[tuple]:
    """(scene, k) of the first `pairs_per_sequence` pairs of each scene (fewer where a scene is shorter),
    at most `limit` in all (None: no limit)."""
    for name, value in (("pairs_per_sequence", pairs_per_sequence), ("limit", limit)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise UserError(f"{name} must be an int >= 1, got {value!r}")
    jobs = [(scene, k) for scene in scenes for k in range(min(pairs_per_sequence, scene.num_frames - 1))]
    return jobs if limit is None else jobs[:limit]


def rendered_pairs(jobs, outputs, device):
    """(scene, k, pair) of each job in order, `render_sequence` once per scene over its frames (each
    frame rendered once), with "nonrigid" too where the scene deforms."""
    scenes = []
    for scene, _ in jobs:
        if not any(scene is s for s in scenes):
            scenes.append(scene)
    for scene in scenes:
        frames = [k for s, k in jobs if s is scene]
        wanted = (*outputs, "nonrigid") if scene.deforming else outputs
        for k, pair in render_sequence(scene, frames, outputs=wanted, device=device):
            yield scene, k, pair


def evaluate(
    methods,
    sequences=None,
    *,
    scenes=None,
    pairs_per_sequence: int = DEFAULT_PAIRS,
    limit: int | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    device=None,
    radius: int = DEFAULT_BOUNDARY_RADIUS,
    progress: bool = True,
    truth_scale: int = 1,
) -> list[dict]:
    """Run `methods` on the first `pairs_per_sequence` pairs of each paper sequence (or scene) and score
    them.

    A method that raises on a pair (any `Exception`: an error of its own, a wrong signature, a None or
    a flow of the wrong shape) fails on that pair only: the row gets NaN metrics and the error, the line
    is shown with the progress, and every other (pair, method) still runs.

    Args:
        methods: names (see `torchflow.methods.get_method`) or `Method`s, at least one.
        sequences: paper sequence names (`torchflow.scene.presets.PAPER_SEQUENCES`); None:
            `TABLE3_SEQUENCES`, unless `scenes` is given.
        scenes: instead of paper sequences, Scenes or scene files (paths; `torchflow.scene.load_scene`), each
            at its own camera's size.
        pairs_per_sequence: pairs 0 .. n - 1 of each sequence (fewer where a sequence is shorter).
        limit: at most this many pairs in all (None: no limit).
        size: (H, W) of the rendered paper sequences, each >= `MIN_SIZE`; refused at once where its
            working memory (`BYTES_PER_PIXEL`) does not fit.
        device: where to render; torch methods run there too.
        radius: occlusion-boundary radius of the metrics, in pixels.
        progress: show a progress bar (tqdm) or progress lines on stderr, and each failure as it happens.
        truth_scale: s, an int >= 1: Spring's subsets score each pixel against the nearest of its s × s
            sub-pixel flows (`torchflow.truth.render_fine_flow`; Spring's is 2); 1: against "flow_all".

    Returns:
        One dict per (pair, method): "sequence", "speed", "texture", "complex" (None for a scene that
        does not say), "pair", "method", "runtime_s", every key of `flow_metrics` and of
        `torchflow.evaluation.spring_report.SPRING_KEYS` (NaN where a region is empty) and "error" (""
        when the method ran, else one line naming the method, the pair and the error; its metrics are
        then NaN).

    Example:
        >>> rows = evaluate(["dis"], ["S1T1"], pairs_per_sequence=1, size=(48, 64))  # doctest: +SKIP
        >>> rows[0]["epe"]  # doctest: +SKIP
    """
    resolved = resolve_methods(methods, get_method)
    if not is_int(truth_scale) or truth_scale < 1:
        raise UserError(f"truth_scale must be an int >= 1 (sub-pixel flows a side), got {truth_scale!r}")
    jobs = pair_jobs(evaluation_scenes(sequences, scenes, size), pairs_per_sequence, limit)
    bar = progress_bar(len(jobs) * len(resolved), progress)
    warm: set[str] = set()
    rows = []
    try:
        for scene, k, pair in rendered_pairs(jobs, OUTPUTS, device):
            fine = None
            if truth_scale != 1:
                fine = render_fine_flow(scene, k, scale=truth_scale, outputs=("flow_all",), device=device)
            for method in resolved:
                bar.set_postfix_str(f"{scene.name} pair {k} {method.name}")
                if method.name not in warm:
                    warm.add(method.name)
                    warm_up(method, pair)
                rows.append(score_flow(method, scene, k, pair, radius, fine)[0])
                if progress and rows[-1]["error"]:
                    say(bar, rows[-1]["error"])
                bar.update(1)
    finally:
        bar.close()
    return rows


def score_flow(method, scene, k: int, pair: dict, radius: int, fine: dict | None = None) -> tuple:
    """`method` on pair k of `scene`: (its row, as `evaluate` returns them; the `call` result (flow,
    seconds, failure line)); `fine`: `render_fine_flow`'s "flow_all" for Spring's subsets, else the
    pair's."""
    row = {
        "sequence": scene.name,
        "speed": scene.meta.get("speed"),
        "texture": scene.meta.get("texture"),
        "complex": scene.meta.get("complex"),
        "pair": k,
        "method": method.name,
    }
    result = call(method, scene.name, k, pair["image1"], pair["image2"])
    flow, seconds, error = result
    if error:
        nan = dict.fromkeys((*FLOW_METRIC_KEYS, *SPRING_KEYS), math.nan)
        return {**row, "runtime_s": math.nan, **nan, "error": error}, result
    truth = (pair["flow"], pair["valid"], pair["object_id"], moving_ids(scene), pair["mask"])
    gt_all = (pair if fine is None else fine)["flow_all"]
    spring = spring_scores(flow, pair["flow"], pair["valid"], gt_all=gt_all, mask=pair["mask"],
                           nonrigid=pair.get("nonrigid"))  # fmt: skip
    return {**row, "runtime_s": seconds, **flow_metrics(flow, *truth, radius), **spring, "error": ""}, result


def summarise(rows: list[dict]) -> list[dict]:
    """Per (sequence, method): the mean over the pairs that ran of every metric and of the run time
    (NaN-aware), with "pairs" the number of pairs that ran, "failed_pairs" the number that failed and
    "texture_contrast" the road texture's RMS contrast (None for a scene without a paper texture)."""
    from torchflow.scene.textures import road_contrasts

    contrasts = road_contrasts()
    groups: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        groups.setdefault((row["sequence"], row["method"]), []).append(row)
    summary = []
    for (_, method), group in groups.items():
        first = group[0]
        ran = [r for r in group if not r.get("error")]
        entry = {key: first[key] for key in ("sequence", "speed", "texture", "complex")}
        entry["texture_contrast"] = None if first["texture"] is None else contrasts[first["texture"] - 1]
        entry.update(method=method, pairs=len(ran), failed_pairs=len(group) - len(ran))
        numeric = [key for key in first if key not in entry and key not in ("pair", "error")]
        entry.update({key: nanmean([r[key] for r in ran]) for key in numeric})
        summary.append(entry)
    return summary


def table3(summary: list[dict]) -> tuple[list[str], list[dict]]:
    """(sequences, rows): the Table 3 sequences that were evaluated (else every evaluated sequence), and
    rows of "method", "renders", "<sequence>_aae", "<sequence>_epe", "runtime_s" and "failed_pairs".

    First one row per evaluated method ("renders": "torchflow"; AAE and EPE NaN where the sequence was
    not evaluated or a pair of it failed; run time the median over the sequences of the per-pair mean),
    then, when a Table 3 sequence was evaluated, one row per method of the paper's Table 3 ("renders":
    "paper (Maya)", its printed values, no run time).
    """
    evaluated = list(dict.fromkeys(entry["sequence"] for entry in summary))
    sequences = [s for s in TABLE3_SEQUENCES if s in evaluated] or evaluated
    by_key = {(entry["sequence"], entry["method"]): entry for entry in summary}
    rows = []
    for method in dict.fromkeys(entry["method"] for entry in summary):
        entries = [by_key[(s, method)] for s in sequences if (s, method) in by_key]
        row: dict = {"method": method, "renders": "torchflow"}
        for sequence in sequences:
            entry = by_key.get((sequence, method))
            complete = entry is not None and entry["failed_pairs"] == 0
            row[f"{sequence}_aae"] = entry["aae"] if complete else math.nan
            row[f"{sequence}_epe"] = entry["epe"] if complete else math.nan
        row["runtime_s"] = median([entry["runtime_s"] for entry in entries])
        row["failed_pairs"] = sum(entry["failed_pairs"] for entry in entries)
        rows.append(row)
    if set(sequences) & set(TABLE3_SEQUENCES):
        for method, values in PAPER_TABLE3.items():
            row = {"method": method, "renders": "paper (Maya)"}
            by_sequence = dict(zip(TABLE3_SEQUENCES, values, strict=True))
            for sequence in sequences:
                row[f"{sequence}_aae"], row[f"{sequence}_epe"] = by_sequence.get(sequence, (math.nan,) * 2)
            rows.append({**row, "runtime_s": math.nan, "failed_pairs": 0})
    return sequences, rows


def _pairs_text(rows: list[dict], sequences: list[str]) -> str:
    """Which pairs ran, e.g. "pairs 0, 1 of each sequence (pair k: frames k and k + 1, from 0)"."""
    pairs = {s: sorted({r["pair"] for r in rows if r["sequence"] == s}) for s in sequences}

    def listed(ks: list[int]) -> str:
        return f"pair{'s' if len(ks) > 1 else ''} {', '.join(str(k) for k in ks)}"

    if len({tuple(ks) for ks in pairs.values()}) == 1:
        listing = f"{listed(next(iter(pairs.values())))} of each sequence"
    else:
        listing = "; ".join(f"{s} {listed(ks)}" for s, ks in pairs.items())
    return f"{listing} (pair k: frames k and k + 1, counted from 0)"


def table3_markdown(rows: list[dict], size: tuple[int, int]) -> str:
    """The paper's Table 3 as Markdown: AAE (degrees) and EPE (px) per method and sequence, ours on
    torchflow's renders at `size` (H, W) beside the paper's on its Maya renders, and the failed runs."""
    sequences, table = table3(summarise(rows))
    height, width = size
    header = ["method", "renders"] + [f"{s} {m}" for s in sequences for m in ("AAE", "EPE")]
    header.append("run time (s/pair)")
    lines = [
        "# Table 3: AAE (degrees) and EPE (pixels) over the valid pixels",
        "",
        f"torchflow rows: torchflow's renders at {width}x{height}, {_pairs_text(rows, sequences)}. "
        f"Paper rows: the values printed in Table 3 of {PAPER_CITATION}, by each method's authors' code "
        "on the paper's own Maya renders at 640x480, over two pairs per sequence that the paper does not "
        "name. The two are different renders of the same scene description, so the rows compare methods "
        "across renderers, not digit by digit.",
        "",
        "| " + " | ".join(header) + " |",
        "| " + " | ".join("---" for _ in header) + " |",
    ]
    for row in table:
        cells = [row["method"], row["renders"]]
        for sequence in sequences:
            for metric in ("aae", "epe"):
                value = row[f"{sequence}_{metric}"]
                failed = row["renders"] == "torchflow" and row["failed_pairs"] and math.isnan(value)
                cells.append("failed" if failed else "–" if math.isnan(value) else f"{value:.4f}")
        cells.append("–" if math.isnan(row["runtime_s"]) else f"{row['runtime_s']:.3f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Run time (torchflow rows only): the median over the sequences of the mean wall-clock time of one "
        f"call per pair, after one warm-up call, on {machine()}, {datetime.date.today().isoformat()}.",
        "",
    ]
    failures = [row["error"] for row in rows if row.get("error")]
    if failures:
        lines += ["Failed runs (every other result stands):", "", *(f"- {line}" for line in failures), ""]
    return "\n".join(lines)


def _plots(summary: list[dict], out: Path) -> list[str]:
    """error_vs_speed.png, error_vs_texture.png (of the paper's sequences), error_vs_runtime.png (EPE and
    AAE); [] without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    methods = list(dict.fromkeys(entry["method"] for entry in summary))
    written = []
    for name, key, label in (
        ("error_vs_speed.png", "speed", "speed (S1-S4: 1-4 × 0.075 m per frame)"),
        ("error_vs_texture.png", "texture_contrast", "road texture RMS contrast (T1-T4)"),
    ):
        if all(e[key] is None for e in summary):  # scenes that are not the paper's have no speed, texture
            continue
        figure, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
        for axis, metric, unit in zip(axes, ("epe", "aae"), ("EPE (px)", "AAE (degrees)"), strict=True):
            for i, method in enumerate(methods):
                for complex_, style, marker in ((False, "-", "o"), (True, "--", "s")):
                    points: dict[float, list[float]] = {}
                    for e in summary:
                        if e["method"] == method and e["complex"] == complex_ and e[key] is not None:
                            points.setdefault(e[key], []).append(e[metric])
                    if points:
                        xs = sorted(points)
                        axis.plot(
                            xs, [nanmean(points[x]) for x in xs], style, marker=marker, color=f"C{i}",
                            label=f"{method} ({'complex' if complex_ else 'plain'})",
                        )  # fmt: skip
            if key == "speed":
                axis.set_xticks([1, 2, 3, 4], ["S1", "S2", "S3", "S4"])
            axis.set_xlabel(label)
            axis.set_ylabel(unit)
            axis.grid(alpha=0.3)
        axes[0].legend(fontsize="small")
        figure.savefig(out / name, dpi=100)
        plt.close(figure)
        written.append(name)
    figure, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for axis, metric, unit in zip(axes, ("epe", "aae"), ("EPE (px)", "AAE (degrees)"), strict=True):
        for i, method in enumerate(methods):
            entries = [e for e in summary if e["method"] == method]
            runtime, error = (
                median([e["runtime_s"] for e in entries]),
                nanmean([e[metric] for e in entries]),
            )
            axis.scatter([runtime], [error], color=f"C{i}", label=method)
            axis.annotate(
                method, (runtime, error), textcoords="offset points", xytext=(4, 4), fontsize="small"
            )
        axis.set_xscale("log")
        axis.set_xlabel("median run time per pair (s, log scale)")
        axis.set_ylabel(f"mean {unit}")
        axis.grid(alpha=0.3)
    figure.savefig(out / "error_vs_runtime.png", dpi=100)
    plt.close(figure)
    return written + ["error_vs_runtime.png"]


def write_report(rows: list[dict], out, *, size: tuple[int, int] = DEFAULT_SIZE) -> list[str]:
    """Write table3.md, table3.csv, grid.csv (per sequence × method), pairs.csv (per pair and method,
    with the error of each failed run), spring.md, spring.csv (`torchflow.evaluation.spring_report`) and
    the plots to folder `out` (created); `size` is the (H, W) the rows were rendered at. Returns the names
    written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(rows)
    write_bytes_atomic(out / "table3.md", table3_markdown(rows, size).encode())
    write_bytes_atomic(out / "table3.csv", csv_bytes(table3(summary)[1]))
    write_bytes_atomic(out / "grid.csv", csv_bytes(summary))
    write_bytes_atomic(out / "pairs.csv", csv_bytes(rows))
    sequences = list(dict.fromkeys(row["sequence"] for row in rows))
    what = f"torchflow's renders at {size[1]}x{size[0]}, {_pairs_text(rows, sequences)}"
    spring = write_spring_report(rows, out, what)
    return ["table3.md", "table3.csv", "grid.csv", "pairs.csv", *spring] + _plots(summary, out)
