"""Evaluating flow methods on the paper's sequences: the paper's Table 3 (AAE and EPE per method on S1T1,
S4T4, complex-S1T1 and complex-S4T4), and every metric over speed × texture × plain/complex with run time.

`evaluate` renders the first pairs of each sequence with `torchflow.render_pair` (flow, mask, valid, both
images, object ids), runs every method on each pair, times each call (after one untimed warm-up call per
method on a small image, so that library loading and first-call set-up are not counted), and scores the
flow over the valid mask with `torchflow.evaluation.metrics.flow_metrics` (moving objects = the scene objects whose
trajectory moves). `write_report` writes table3.md, table3.csv, grid.csv, pairs.csv and, when matplotlib
is importable, error_vs_speed.png, error_vs_texture.png and error_vs_runtime.png.
"""

from __future__ import annotations

import csv
import functools
import io
import math
import statistics
import time
from pathlib import Path

import torch
import torch.nn.functional as F

from torchflow.errors import UserError
from torchflow.evaluation.metrics import DEFAULT_BOUNDARY_RADIUS, flow_metrics
from torchflow.io.atomic import write_bytes_atomic
from torchflow.methods import Method, get_method
from torchflow.progress import progress
from torchflow.scene.presets import PAPER_SEQUENCES, paper_sequence
from torchflow.truth import render_pair

PRESETS = {"paper": PAPER_SEQUENCES}
TABLE3_SEQUENCES = ("S1T1", "S4T4", "complex-S1T1", "complex-S4T4")
PAPER_TABLE3_METHODS = ("TV-L1", "Classic+NL-Fast", "PolarOF", "MDP-Flow2")
PAPER_NAMES = {"tvl1": "TV-L1"}  # our methods that the paper's Table 3 also evaluates
PAPER_VALUES_NOTE = "paper values not available here"
PAPER_DOI = "doi:10.1007/s11042-013-1771-7"
OUTPUTS = ("flow", "mask", "valid", "image1", "image2", "object_id")
WARMUP_SIZE = (48, 64)  # (H, W) of the untimed warm-up call


_progress = functools.partial(progress, desc="evaluate", unit="run")


def _moving_ids(scene) -> tuple[int, ...]:
    return tuple(obj.object_id for obj in scene.objects if obj.trajectory.moving)


def _timed(method: Method, image1: torch.Tensor, image2: torch.Tensor) -> tuple[torch.Tensor, float]:
    cuda = image1.device.type == "cuda"
    if cuda:
        torch.cuda.synchronize(image1.device)
    start = time.perf_counter()
    with torch.no_grad():
        flow = method(image1, image2)
    if cuda:
        torch.cuda.synchronize(image1.device)
    return flow, time.perf_counter() - start


def evaluate(
    methods,
    sequences=TABLE3_SEQUENCES,
    *,
    pairs_per_sequence: int = 1,
    limit: int | None = None,
    size: tuple[int, int] = (640, 480),
    device=None,
    radius: int = DEFAULT_BOUNDARY_RADIUS,
    progress: bool = True,
) -> list[dict]:
    """Run `methods` on the first `pairs_per_sequence` pairs of each paper sequence and score them.

    Args:
        methods: names (see `torchflow.methods.get_method`) or `Method`s.
        sequences: paper sequence names (`torchflow.scene.presets.PAPER_SEQUENCES`).
        pairs_per_sequence: pairs 0 .. n - 1 of each sequence (fewer where a sequence is shorter).
        limit: at most this many pairs in all (None: no limit).
        size: (width, height) of the rendered frames.
        device: where to render; torch methods run there too.
        radius: occlusion-boundary radius of the metrics, in pixels.
        progress: show a progress bar (tqdm) or progress lines on stderr.

    Returns:
        One dict per (pair, method): "sequence", "speed", "texture", "complex", "pair", "method",
        "runtime_s" and every key of `flow_metrics` (NaN where a region is empty).
    """
    resolved = [m if isinstance(m, Method) else get_method(m) for m in methods]
    for method in resolved:
        missing = method.missing()
        if missing:
            raise ImportError(f'method {method.name!r} needs {", ".join(missing)}: pip install -e ".[eval]"')
    if pairs_per_sequence < 1:
        raise UserError(f"pairs_per_sequence must be >= 1, got {pairs_per_sequence}")
    width, height = size
    scenes = [paper_sequence(name, width=width, height=height) for name in sequences]
    jobs = [(scene, k) for scene in scenes for k in range(min(pairs_per_sequence, scene.num_frames - 1))]
    jobs = jobs if limit is None else jobs[:limit]
    bar = _progress(len(jobs) * len(resolved), progress)
    warm: set[str] = set()
    rows = []
    try:
        for scene, k in jobs:
            bar.set_postfix_str(f"{scene.name} pair {k} rendering")
            pair = render_pair(scene, k, outputs=OUTPUTS, device=device)
            moving = _moving_ids(scene)
            for method in resolved:
                bar.set_postfix_str(f"{scene.name} pair {k} {method.name}")
                if method.name not in warm:
                    small = [
                        F.interpolate(pair[key][None], size=WARMUP_SIZE, mode="area")[0]
                        for key in OUTPUTS[3:5]
                    ]
                    _timed(method, *small)
                    warm.add(method.name)
                flow, seconds = _timed(method, pair["image1"], pair["image2"])
                metrics = flow_metrics(
                    flow, pair["flow"], pair["valid"], pair["object_id"], moving, pair["mask"], radius
                )
                rows.append(
                    {
                        "sequence": scene.name,
                        "speed": scene.meta["speed"],
                        "texture": scene.meta["texture"],
                        "complex": scene.meta["complex"],
                        "pair": k,
                        "method": method.name,
                        "runtime_s": seconds,
                        **metrics,
                    }
                )
                bar.update(1)
    finally:
        bar.close()
    return rows


def _nanmean(values) -> float:
    finite = [v for v in values if not math.isnan(v)]
    return sum(finite) / len(finite) if finite else math.nan


def _median(values) -> float:
    """Median of run times: robust to a call slowed by a busy host."""
    finite = [v for v in values if not math.isnan(v)]
    return statistics.median(finite) if finite else math.nan


def summarise(rows: list[dict]) -> list[dict]:
    """Per (sequence, method): the mean over pairs of every metric and of the run time (NaN-aware), with
    "pairs" the number of pairs and "texture_contrast" the road texture's RMS contrast."""
    from torchflow.scene.textures import road_contrasts

    contrasts = road_contrasts()
    groups: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        groups.setdefault((row["sequence"], row["method"]), []).append(row)
    summary = []
    for (_, method), group in groups.items():
        first = group[0]
        entry = {key: first[key] for key in ("sequence", "speed", "texture", "complex")}
        entry["texture_contrast"] = contrasts[first["texture"] - 1]
        entry.update(method=method, pairs=len(group))
        numeric = [key for key in first if key not in entry and key != "pair"]
        entry.update({key: _nanmean([r[key] for r in group]) for key in numeric})
        summary.append(entry)
    return summary


def _format(value) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def _csv(rows: list[dict]) -> bytes:
    buffer = io.StringIO()
    if rows:
        writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows({key: _format(value) for key, value in row.items()} for row in rows)
    return buffer.getvalue().encode()


def _paper_cell(method: str) -> str:
    if method in PAPER_NAMES:
        return f"{PAPER_NAMES[method]}: {PAPER_VALUES_NOTE}"
    return "not in the paper's Table 3"


def table3(summary: list[dict]) -> tuple[list[str], list[dict]]:
    """(sequences, rows): the Table 3 sequences that were evaluated (else every evaluated sequence) and one
    row per method with "<sequence>_aae", "<sequence>_epe", "runtime_s" (median over those sequences of
    the per-sequence mean) and "paper_table3"."""
    evaluated = list(dict.fromkeys(entry["sequence"] for entry in summary))
    sequences = [s for s in TABLE3_SEQUENCES if s in evaluated] or evaluated
    by_key = {(entry["sequence"], entry["method"]): entry for entry in summary}
    rows = []
    for method in dict.fromkeys(entry["method"] for entry in summary):
        row: dict = {"method": method}
        for sequence in sequences:
            entry = by_key.get((sequence, method), {})
            row[f"{sequence}_aae"] = entry.get("aae", math.nan)
            row[f"{sequence}_epe"] = entry.get("epe", math.nan)
        row["runtime_s"] = _median(
            [by_key[(s, method)]["runtime_s"] for s in sequences if (s, method) in by_key]
        )
        row["paper_table3"] = _paper_cell(method)
        rows.append(row)
    return sequences, rows


def table3_markdown(summary: list[dict], size: tuple[int, int], pairs_per_sequence: int) -> str:
    """The paper's Table 3 as Markdown: AAE (degrees) and EPE (px) per method and sequence."""
    sequences, rows = table3(summary)
    header = ["method"] + [f"{s} {m}" for s in sequences for m in ("AAE", "EPE")]
    header += ["run time (s/pair, median)", "paper's Table 3"]
    lines = [
        f"# Table 3: AAE (degrees) and EPE (pixels) over valid pixels, at {size[0]}x{size[1]}, first "
        f"{pairs_per_sequence} pair(s) per sequence",
        "",
        "| " + " | ".join(header) + " |",
        "| " + " | ".join("---" for _ in header) + " |",
    ]
    for row in rows:
        cells = [row["method"]]
        for sequence in sequences:
            cells += [f"{row[f'{sequence}_aae']:.2f}", f"{row[f'{sequence}_epe']:.3f}"]
        cells += [f"{row['runtime_s']:.3f}", row["paper_table3"]]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        f"The paper evaluates {', '.join(PAPER_TABLE3_METHODS)} on its Maya-rendered 640x480 sequences; "
        f"{PAPER_VALUES_NOTE}: the paper's figures could not be looked up where this code was written, so "
        f"none is quoted (Onkarappa & Sappa, Multimed Tools Appl 2013, {PAPER_DOI}, Table 3). Run time is "
        "the median over the sequences of the wall-clock time of one call on this machine.",
        "",
    ]
    return "\n".join(lines)


def _plots(summary: list[dict], out: Path) -> list[str]:
    """error_vs_speed.png, error_vs_texture.png, error_vs_runtime.png (EPE and AAE); [] without matplotlib."""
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
        figure, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
        for axis, metric, unit in zip(axes, ("epe", "aae"), ("EPE (px)", "AAE (degrees)"), strict=True):
            for i, method in enumerate(methods):
                for complex_, style, marker in ((False, "-", "o"), (True, "--", "s")):
                    points: dict[float, list[float]] = {}
                    for e in summary:
                        if e["method"] == method and e["complex"] == complex_:
                            points.setdefault(e[key], []).append(e[metric])
                    if points:
                        xs = sorted(points)
                        axis.plot(
                            xs, [_nanmean(points[x]) for x in xs], style, marker=marker, color=f"C{i}",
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
                _median([e["runtime_s"] for e in entries]),
                _nanmean([e[metric] for e in entries]),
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


def write_report(rows: list[dict], out, *, size: tuple[int, int], pairs_per_sequence: int) -> list[str]:
    """Write table3.md, table3.csv, grid.csv (per sequence × method), pairs.csv (per pair) and the plots
    to folder `out` (created); returns the names written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(rows)
    write_bytes_atomic(out / "table3.md", table3_markdown(summary, size, pairs_per_sequence).encode())
    write_bytes_atomic(out / "table3.csv", _csv(table3(summary)[1]))
    write_bytes_atomic(out / "grid.csv", _csv(summary))
    write_bytes_atomic(out / "pairs.csv", _csv(rows))
    return ["table3.md", "table3.csv", "grid.csv", "pairs.csv"] + _plots(summary, out)
