"""Evaluating flow methods on the paper's sequences: the paper's Table 3 (AAE and EPE per method on S1T1,
S4T4, complex-S1T1 and complex-S4T4) beside the paper's own values, and every metric over speed × texture
× plain/complex with run time.

`evaluate` renders the first pairs of each sequence in frame order with `torchflow.render_sequence`
(flow, mask, valid, both images, object ids; each frame once, every pair bit-identical to `render_pair`),
runs every method on each pair, times each call (after one untimed warm-up call per method on a small
image, so that library loading and first-call set-up are not counted), and scores the flow over the valid
mask with `torchflow.evaluation.metrics.flow_metrics` (moving objects = the scene objects whose
trajectory moves). A method that raises (including a wrong signature, a None or a flow of the wrong
shape) fails on that pair only: its row records the error and the run goes on. `write_report`
writes table3.md, table3.csv, grid.csv, pairs.csv and, when matplotlib is importable,
error_vs_speed.png, error_vs_texture.png and error_vs_runtime.png.

The paper's values (`PAPER_TABLE3`) are from Onkarappa & Sappa, "Synthetic sequences and ground-truth
flow field generation for algorithm validation", Multimedia Tools and Applications 2015,
doi:10.1007/s11042-013-1771-7, Table 3: its methods' authors' code on its Maya renders at 640x480, for
two pairs of each sequence that the paper does not name.
"""

from __future__ import annotations

import contextlib
import csv
import datetime
import functools
import io
import math
import os
import platform
import statistics
import sys
import time
import traceback
from pathlib import Path

import torch
import torch.nn.functional as F

from torchflow.errors import UserError
from torchflow.evaluation.metrics import DEFAULT_BOUNDARY_RADIUS, FLOW_METRIC_KEYS, flow_metrics
from torchflow.io.atomic import write_bytes_atomic
from torchflow.methods import Method, get_method
from torchflow.progress import progress
from torchflow.scene.presets import PAPER_SEQUENCES, paper_sequence
from torchflow.truth import render_sequence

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
DEFAULT_SIZE = (480, 640)  # (H, W), the paper's
DEFAULT_PAIRS = 2  # the paper's Table 3 is over two pairs per sequence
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


def _failure(method: Method, sequence: str, k: int, error: Exception) -> str:
    """One line naming the method, the pair and the error, with the innermost line outside torchflow."""
    package = str(Path(__file__).resolve().parents[1])
    frames = [f for f in traceback.extract_tb(error.__traceback__) if not f.filename.startswith(package)]
    where = f" (at {frames[-1].filename}:{frames[-1].lineno})" if frames else ""
    message = " ".join(str(error).split())  # one line, whatever the exception holds
    return f"method {method.name!r} failed on {sequence} pair {k}: {type(error).__name__}: {message}{where}"


def _say(bar, line: str) -> None:
    """A line on stderr that does not break a tqdm bar."""
    if hasattr(bar, "write"):
        bar.write(line, file=sys.stderr)
    else:
        print(line, file=sys.stderr, flush=True)


def _check_size(size) -> tuple[int, int]:
    """(height, width) as two ints >= 8, or a UserError naming `size`."""
    try:
        height, width = size
    except (TypeError, ValueError):
        raise UserError(f"size must be (height, width) in pixels, got {size!r}") from None
    if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 8 for n in (height, width)):
        raise UserError(f"size must be (height, width), two ints >= 8, got {size!r}")
    return height, width


def evaluate(
    methods,
    sequences=TABLE3_SEQUENCES,
    *,
    pairs_per_sequence: int = DEFAULT_PAIRS,
    limit: int | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    device=None,
    radius: int = DEFAULT_BOUNDARY_RADIUS,
    progress: bool = True,
) -> list[dict]:
    """Run `methods` on the first `pairs_per_sequence` pairs of each paper sequence and score them.

    A method that raises on a pair (any `Exception`: an error of its own, a wrong signature, a None or
    a flow of the wrong shape) fails on that pair only: the row gets NaN metrics and the error, the line
    is shown with the progress, and every other (pair, method) still runs.

    Args:
        methods: names (see `torchflow.methods.get_method`) or `Method`s.
        sequences: paper sequence names (`torchflow.scene.presets.PAPER_SEQUENCES`).
        pairs_per_sequence: pairs 0 .. n - 1 of each sequence (fewer where a sequence is shorter).
        limit: at most this many pairs in all (None: no limit).
        size: (height, width) of the rendered frames.
        device: where to render; torch methods run there too.
        radius: occlusion-boundary radius of the metrics, in pixels.
        progress: show a progress bar (tqdm) or progress lines on stderr, and each failure as it happens.

    Returns:
        One dict per (pair, method): "sequence", "speed", "texture", "complex", "pair", "method",
        "runtime_s", every key of `flow_metrics` (NaN where a region is empty) and "error" ("" when the
        method ran, else one line naming the method, the pair and the error; its metrics are then NaN).

    Example:
        >>> rows = evaluate(["dis"], ["S1T1"], pairs_per_sequence=1, size=(48, 64))  # doctest: +SKIP
        >>> rows[0]["epe"]  # doctest: +SKIP
    """
    resolved = [m if isinstance(m, Method) else get_method(m) for m in methods]
    for method in resolved:
        missing = method.missing()
        if missing:
            raise ImportError(f'method {method.name!r} needs {", ".join(missing)}: pip install -e ".[eval]"')
    if pairs_per_sequence < 1:
        raise UserError(f"pairs_per_sequence must be >= 1, got {pairs_per_sequence}")
    height, width = _check_size(size)
    scenes = [paper_sequence(name, size=(height, width)) for name in sequences]
    jobs = [(scene, k) for scene in scenes for k in range(min(pairs_per_sequence, scene.num_frames - 1))]
    jobs = jobs if limit is None else jobs[:limit]
    bar = _progress(len(jobs) * len(resolved), progress)
    warm: set[str] = set()
    rows = []
    try:
        for scene in scenes:
            frames = [k for s, k in jobs if s is scene]
            pairs = render_sequence(scene, frames, outputs=OUTPUTS, device=device)
            for k in frames:
                bar.set_postfix_str(f"{scene.name} pair {k} rendering")
                _, pair = next(pairs)
                for method in resolved:
                    bar.set_postfix_str(f"{scene.name} pair {k} {method.name}")
                    if method.name not in warm:
                        warm.add(method.name)
                        _warm_up(method, pair)
                    rows.append(_run(method, scene, k, pair, radius))
                    if progress and rows[-1]["error"]:
                        _say(bar, rows[-1]["error"])
                    bar.update(1)
    finally:
        bar.close()
    return rows


def _warm_up(method: Method, pair: dict) -> None:
    """One untimed call on the pair's images shrunk to WARMUP_SIZE; an error is left to the timed call,
    which reports it naming the pair."""
    small = [F.interpolate(pair[key][None], size=WARMUP_SIZE, mode="area")[0] for key in ("image1", "image2")]
    try:
        _timed(method, *small)
    except Exception:
        pass


def _run(method: Method, scene, k: int, pair: dict, radius: int) -> dict:
    """The row of `method` on pair k of `scene` (module docstring of `evaluate`'s rows)."""
    row = {
        "sequence": scene.name,
        "speed": scene.meta["speed"],
        "texture": scene.meta["texture"],
        "complex": scene.meta["complex"],
        "pair": k,
        "method": method.name,
    }
    try:
        flow, seconds = _timed(method, pair["image1"], pair["image2"])
    except Exception as error:
        nan = dict.fromkeys(FLOW_METRIC_KEYS, math.nan)
        return {**row, "runtime_s": math.nan, **nan, "error": _failure(method, scene.name, k, error)}
    truth = (pair["flow"], pair["valid"], pair["object_id"], _moving_ids(scene), pair["mask"])
    return {**row, "runtime_s": seconds, **flow_metrics(flow, *truth, radius), "error": ""}


def _nanmean(values) -> float:
    finite = [v for v in values if not math.isnan(v)]
    return sum(finite) / len(finite) if finite else math.nan


def _median(values) -> float:
    """Median of run times: robust to a call slowed by a busy host."""
    finite = [v for v in values if not math.isnan(v)]
    return statistics.median(finite) if finite else math.nan


def summarise(rows: list[dict]) -> list[dict]:
    """Per (sequence, method): the mean over the pairs that ran of every metric and of the run time
    (NaN-aware), with "pairs" the number of pairs that ran, "failed_pairs" the number that failed and
    "texture_contrast" the road texture's RMS contrast."""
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
        entry["texture_contrast"] = contrasts[first["texture"] - 1]
        entry.update(method=method, pairs=len(ran), failed_pairs=len(group) - len(ran))
        numeric = [key for key in first if key not in entry and key not in ("pair", "error")]
        entry.update({key: _nanmean([r[key] for r in ran]) for key in numeric})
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
        row["runtime_s"] = _median([entry["runtime_s"] for entry in entries])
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


def _machine() -> str:
    """The CPU model, logical CPUs and torch version, for the run-time note."""
    model = platform.processor() or platform.machine()
    with contextlib.suppress(OSError, StopIteration):
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        model = next(line.split(":", 1)[1].strip() for line in lines if line.startswith("model name"))
    return f"{model}, {os.cpu_count()} logical CPUs, torch {torch.__version__}"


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
        f"call per pair, after one warm-up call, on {_machine()}, {datetime.date.today().isoformat()}.",
        "",
    ]
    failures = [row["error"] for row in rows if row.get("error")]
    if failures:
        lines += ["Failed runs (every other result stands):", "", *(f"- {line}" for line in failures), ""]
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


def write_report(rows: list[dict], out, *, size: tuple[int, int] = DEFAULT_SIZE) -> list[str]:
    """Write table3.md, table3.csv, grid.csv (per sequence × method), pairs.csv (per pair and method,
    with the error of each failed run) and the plots to folder `out` (created); `size` is the (H, W) the
    rows were rendered at. Returns the names written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(rows)
    write_bytes_atomic(out / "table3.md", table3_markdown(rows, size).encode())
    write_bytes_atomic(out / "table3.csv", _csv(table3(summary)[1]))
    write_bytes_atomic(out / "grid.csv", _csv(summary))
    write_bytes_atomic(out / "pairs.csv", _csv(rows))
    return ["table3.md", "table3.csv", "grid.csv", "pairs.csv"] + _plots(summary, out)
