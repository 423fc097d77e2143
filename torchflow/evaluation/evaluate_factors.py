"""What each image-formation factor does to flow methods: error against factor strength, on the same pairs.

`factor_study` renders the first pairs of some paper sequences once plain (ground truth and images), then
for each factor of `FACTOR_STUDY` and each of its strengths renders the images only (a factor changes
images, never the ground truth: `torchflow.scene.presets.FACTOR_STRENGTHS`), runs every method on them and
scores the flow against the plain pair's ground truth with `flow_metrics` (EPE, AAE, Fl-all over the valid
pixels). Strength 0 of every factor is the plain pair itself. Beside the methods' errors it gives the
NRMSE of the back-warp of frame t + 1 onto frame t with the exact flow (`torchflow.evaluation.validate`):
how far the factor breaks brightness constancy, whatever the method. `write_factor_report` writes
factors.csv (one row per pair, factor, strength and method), factors.md (the mean over the pairs) and,
when matplotlib is importable, factors.png (EPE, AAE, Fl-all and NRMSE against strength, per factor).

This extends the paper's analysis of speed, texture and complexity (Onkarappa & Sappa 2015, Table 3) to
the effects the paper names as future work.
"""

from __future__ import annotations

import datetime
import math
from pathlib import Path

from torchflow.arguments import check_size
from torchflow.errors import UserError
from torchflow.evaluation.common import (
    call,
    csv_bytes,
    machine,
    moving_ids,
    nanmean,
    progress_bar,
    resolve_methods,
    say,
    warm_up,
)
from torchflow.evaluation.evaluate import BYTES_PER_PIXEL, MIN_SIZE
from torchflow.evaluation.metrics import DEFAULT_BOUNDARY_RADIUS, flow_metrics
from torchflow.evaluation.validate import backward_warp, nrmse
from torchflow.io.atomic import write_bytes_atomic
from torchflow.methods import get_method
from torchflow.scene.presets import FACTOR_STRENGTHS, apply_strengths, paper_sequence
from torchflow.truth import render_pair

__all__ = [
    "DEFAULT_METHODS",
    "DEFAULT_PAIRS",
    "DEFAULT_SEQUENCES",
    "DEFAULT_SIZE",
    "FACTOR_STUDY",
    "METRICS",
    "TRUTH",
    "factor_study",
    "factors_markdown",
    "summarise_factors",
    "write_factor_report",
]

FACTOR_STUDY: dict[str, tuple[float, ...]] = {
    "blur": (0.0, 0.25, 0.5, 1.0),
    "fog": (0.0, 0.01, 0.02, 0.05),
    "noise": (0.0, 0.01, 0.02, 0.05),
    "exposure": (0.0, 0.1, 0.25, 0.5),
    "dusk": (0.0, 0.5, 1.0),
    "shadows": (0.0, 0.5, 1.0),
    "wet": (0.0, 0.5, 1.0),
}
"""Factor (a keyword of `FACTOR_STRENGTHS`) -> the strengths studied, 0 (the plain pair) first."""
DEFAULT_SEQUENCES = ("S1T1", "S4T4", "complex-S4T4")
DEFAULT_METHODS = ("dis", "horn-schunck")
DEFAULT_SIZE = (120, 160)  # (H, W): cheap by default
DEFAULT_PAIRS = 1
METRICS = ("epe", "aae", "fl_all")
TRUTH = ("flow", "mask", "valid", "object_id", "image1", "image2")


def factor_study(
    methods=DEFAULT_METHODS,
    sequences=DEFAULT_SEQUENCES,
    factors=None,
    *,
    pairs_per_sequence: int = DEFAULT_PAIRS,
    size: tuple[int, int] = DEFAULT_SIZE,
    device=None,
    radius: int = DEFAULT_BOUNDARY_RADIUS,
    progress: bool = True,
) -> list[dict]:
    """Run `methods` on the first pairs of `sequences` under each factor at each strength (module docstring).

    A method that raises on a pair fails on that pair only (its row has NaN metrics and the error).

    Args:
        methods: names (`torchflow.methods.get_method`) or `Method`s.
        sequences: paper sequence names (`torchflow.scene.presets.PAPER_SEQUENCES`).
        factors: {factor: strengths} (keywords of `FACTOR_STRENGTHS`); None: `FACTOR_STUDY`; a list of
            names: those of `FACTOR_STUDY`.
        pairs_per_sequence: pairs 0 .. n - 1 of each sequence.
        size: (height, width) of the rendered frames.
        device: where to render; torch methods run there too.
        radius: occlusion-boundary radius of the metrics, in pixels.
        progress: show a progress bar and each failure as it happens.

    Returns:
        One dict per (pair, factor, strength, method): "sequence", "pair", "factor", "strength",
        "method", "nrmse" (of the back-warp with the exact flow, the same for every method), "runtime_s",
        "epe", "aae", "fl_all" and "error" ("" when the method ran).

    Example:
        >>> rows = factor_study(["dis"], ["S4T4"], {"fog": (0.0, 0.02)}, size=(60, 80))  # doctest: +SKIP
    """
    study = _check_factors(factors)
    resolved = resolve_methods(methods, get_method)
    if (
        isinstance(pairs_per_sequence, bool)
        or not isinstance(pairs_per_sequence, int)
        or pairs_per_sequence < 1
    ):
        raise UserError(f"pairs_per_sequence must be an int >= 1, got {pairs_per_sequence!r}")
    height, width = check_size(size, minimum=MIN_SIZE, bytes_per_pixel=BYTES_PER_PIXEL)
    cases = [(factor, s) for factor, strengths in study.items() for s in strengths]
    scenes = [paper_sequence(name, size=(height, width)) for name in sequences]
    jobs = [(scene, k) for scene in scenes for k in range(min(pairs_per_sequence, scene.num_frames - 1))]
    bar = progress_bar(len(jobs) * len(cases) * len(resolved), progress)
    warm: set[str] = set()
    rows = []
    try:
        for scene, k in jobs:
            plain = render_pair(scene, k, outputs=TRUTH, device=device)
            for factor, strength in cases:
                bar.set_postfix_str(f"{scene.name} pair {k} {factor}={strength:g}")
                pair = plain if strength == 0 else _images(scene, k, factor, strength, plain, device)
                warped, mask = backward_warp(pair["image2"], plain["flow"], plain["valid"])
                error = nrmse(pair["image1"], warped, mask)
                for method in resolved:
                    if method.name not in warm:
                        warm.add(method.name)
                        warm_up(method, pair)
                    row = {"sequence": scene.name, "pair": k, "factor": factor, "strength": strength}
                    rows.append(
                        {**row, "method": method.name, "nrmse": error, **_run(method, scene, k, pair, radius)}
                    )
                    if progress and rows[-1]["error"]:
                        say(bar, rows[-1]["error"])
                    bar.update(1)
    finally:
        bar.close()
    return rows


def _check_factors(factors) -> dict[str, tuple[float, ...]]:
    if factors is None:
        return dict(FACTOR_STUDY)
    if isinstance(factors, (list, tuple)):
        unknown = [name for name in factors if name not in FACTOR_STUDY]
        if unknown:
            raise UserError(f"unknown factors {unknown}; choose from {list(FACTOR_STUDY)}")
        return {name: FACTOR_STUDY[name] for name in factors}
    if not isinstance(factors, dict) or not factors:
        raise UserError(f"factors must be None, a list of names or {{factor: strengths}}, got {factors!r}")
    for name, strengths in factors.items():
        if name not in FACTOR_STRENGTHS:
            raise UserError(f"unknown factor {name!r}; choose from {sorted(FACTOR_STRENGTHS)}")
        if not isinstance(strengths, (list, tuple)) or not strengths:
            raise UserError(f"factors[{name!r}] must be a non-empty list of strengths, got {strengths!r}")
    return {name: tuple(float(s) for s in strengths) for name, strengths in factors.items()}


def _images(scene, k: int, factor: str, strength: float, plain: dict, device) -> dict:
    """The plain pair with the images of `scene` under `factor` at `strength` (the same ground truth)."""
    images = render_pair(
        apply_strengths(scene, {factor: strength}), k, outputs=("image1", "image2"), device=device
    )
    return {**plain, "image1": images["image1"], "image2": images["image2"]}


def _run(method, scene, k: int, pair: dict, radius: int) -> dict:
    flow, seconds, error = call(method, scene.name, k, pair["image1"], pair["image2"])
    if error:
        return {"runtime_s": math.nan, **dict.fromkeys(METRICS, math.nan), "error": error}
    truth = (pair["flow"], pair["valid"], pair["object_id"], moving_ids(scene), pair["mask"])
    metrics = flow_metrics(flow, *truth, radius)
    return {"runtime_s": seconds, **{key: metrics[key] for key in METRICS}, "error": ""}


def summarise_factors(rows: list[dict]) -> list[dict]:
    """Per (factor, strength, method): the mean over the pairs that ran of NRMSE, EPE, AAE, Fl-all and
    run time, with "pairs" and "failed_pairs"."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault((row["factor"], row["strength"], row["method"]), []).append(row)
    summary = []
    for (factor, strength, method), group in groups.items():
        ran = [r for r in group if not r["error"]]
        entry = {"factor": factor, "strength": strength, "method": method, "pairs": len(ran)}
        entry["failed_pairs"] = len(group) - len(ran)
        entry["nrmse"] = nanmean([r["nrmse"] for r in group])
        entry.update({key: nanmean([r[key] for r in ran]) for key in (*METRICS, "runtime_s")})
        summary.append(entry)
    return summary


def factors_markdown(rows: list[dict], size: tuple[int, int]) -> str:
    """The mean over the pairs of NRMSE and each method's EPE / AAE / Fl-all per factor and strength."""
    summary = summarise_factors(rows)
    methods = list(dict.fromkeys(e["method"] for e in summary))
    by_key = {(e["factor"], e["strength"], e["method"]): e for e in summary}
    height, width = size
    sequences = ", ".join(dict.fromkeys(r["sequence"] for r in rows))
    pairs = sorted({r["pair"] for r in rows})
    header = ["factor", "strength", "sets", "NRMSE"] + [
        f"{m} {x}" for m in methods for x in ("EPE", "AAE", "Fl")
    ]
    lines = [
        "# Flow error against factor strength",
        "",
        f"Sequences {sequences}, pair{'s' if len(pairs) > 1 else ''} {', '.join(map(str, pairs))} of each, "
        f"at {width}x{height}; each cell the mean over those pairs. NRMSE: back-warp of frame t + 1 onto t "
        "with the exact flow (brightness constancy broken by the factor); EPE in px, AAE in degrees, "
        "Fl-all in % of valid pixels. Strength 0 is the plain pair.",
        "",
        "| " + " | ".join(header) + " |",
        "| " + " | ".join("---" for _ in header) + " |",
    ]
    for factor, strength in dict.fromkeys((e["factor"], e["strength"]) for e in summary):
        first = by_key[(factor, strength, methods[0])]
        cells = [factor, f"{strength:g}", FACTOR_STRENGTHS[factor].sets, _cell(first["nrmse"], 4)]
        for method in methods:
            e = by_key.get((factor, strength, method))
            for key, digits, scale in (("epe", 3, 1), ("aae", 2, 1), ("fl_all", 2, 1)):
                cells.append("–" if e is None else _cell(e[key] * scale, digits))
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"On {machine()}, {datetime.date.today().isoformat()}.", ""]
    failures = [row["error"] for row in rows if row["error"]]
    if failures:
        lines += ["Failed runs (every other result stands):", "", *(f"- {line}" for line in failures), ""]
    return "\n".join(lines)


def _cell(value: float, digits: int) -> str:
    return "nan" if math.isnan(value) else f"{value:.{digits}f}"


def _plot(summary: list[dict], out: Path) -> list[str]:
    """factors.png: one column per factor, rows EPE, AAE, Fl-all and NRMSE against strength; [] without
    matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    factors = list(dict.fromkeys(e["factor"] for e in summary))
    methods = list(dict.fromkeys(e["method"] for e in summary))
    rows = (
        ("epe", "EPE (px)", 1),
        ("aae", "AAE (degrees)", 1),
        ("fl_all", "Fl-all (%)", 1),
        ("nrmse", "back-warp NRMSE", 1),
    )
    figure, axes = plt.subplots(
        len(rows), len(factors), figsize=(2.6 * len(factors) + 1, 2.2 * len(rows) + 0.5),
        squeeze=False, constrained_layout=True,
    )  # fmt: skip
    for j, factor in enumerate(factors):
        for i, (key, label, scale) in enumerate(rows):
            axis = axes[i][j]
            for m, method in enumerate(methods if key != "nrmse" else methods[:1]):
                points = sorted(
                    (e["strength"], e[key] * scale)
                    for e in summary
                    if e["factor"] == factor and e["method"] == method
                )
                xs, ys = zip(*points, strict=True)
                axis.plot(xs, ys, "-o", color=f"C{m}" if key != "nrmse" else "k", markersize=3,
                          label=method if key != "nrmse" else "exact flow")  # fmt: skip
            axis.grid(alpha=0.3)
            if j == 0:
                axis.set_ylabel(label)
            if i == len(rows) - 1:
                axis.set_xlabel(
                    f"{factor} ({FACTOR_STRENGTHS[factor].sets.split(' (')[0].split(',')[0]})",
                    fontsize="small",
                )
            if i == 0:
                axis.set_title(factor)
    axes[0][0].legend(fontsize="small")
    figure.savefig(out / "factors.png", dpi=100)
    plt.close(figure)
    return ["factors.png"]


def write_factor_report(rows: list[dict], out, *, size: tuple[int, int] = DEFAULT_SIZE) -> list[str]:
    """Write factors.csv (every row), factors_summary.csv, factors.md and factors.png to folder `out`
    (created); `size` is the (H, W) the rows were rendered at. Returns the names written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise_factors(rows)
    write_bytes_atomic(out / "factors.csv", csv_bytes(rows))
    write_bytes_atomic(out / "factors_summary.csv", csv_bytes(summary))
    write_bytes_atomic(out / "factors.md", factors_markdown(rows, size).encode())
    return ["factors.csv", "factors_summary.csv", "factors.md"] + _plot(summary, out)
