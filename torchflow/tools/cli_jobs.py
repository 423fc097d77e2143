"""`torchflow validate`, `evaluate` and `export`: the jobs that read or write datasets and reports."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch

from torchflow.errors import UserError
from torchflow.tools.cli_args import (
    PAPER_HINT,
    _add_device,
    _add_progress,
    _add_size,
    _command,
    _names,
    library_default,
)


def _existing_file(path: str, role: str) -> Path:
    """`path` as a Path, or a UserError naming `role` (IMAGE1, FLOW, ...) if no such file exists."""
    file = Path(path)
    if not file.is_file():
        raise UserError(f"{role} {path}: no such file")
    return file


def _read_image(path: Path) -> torch.Tensor:
    """An 8- or 16-bit grey, RGB or RGBA PNG -> (C, H, W) float32 in [0, 1], C = 1 or 3 (alpha dropped)."""
    from torchflow.io.png import read_png

    array = read_png(path)
    scale = 255.0 if array.dtype == np.uint8 else 65535.0
    planes = array[:, :, None] if array.ndim == 2 else array[:, :, :3]  # H×W×C
    return torch.from_numpy(np.ascontiguousarray(planes.transpose(2, 0, 1), np.float32) / np.float32(scale))


def _read_flow(path: Path) -> tuple[torch.Tensor, torch.Tensor | None]:
    """A .flo (unknown -> NaN), KITTI flow .png (with its valid channel) or .exr ("u", "v") file by extension.

    Returns (2, H, W) float32 flow and an (H, W) bool valid mask, or None where NaN marks invalid pixels.
    """
    from torchflow.io import read_exr_flow, read_flo, read_kitti_flow

    suffix = path.suffix.lower()
    if suffix == ".flo":
        return read_flo(path, unknown_to_nan=True), None
    if suffix == ".png":
        return read_kitti_flow(path)
    if suffix == ".exr":
        return read_exr_flow(path), None
    raise UserError(f"FLOW {path}: unknown extension {path.suffix!r}; expected .flo, .png (KITTI) or .exr")


def _error_image(image1: torch.Tensor, warped: torch.Tensor, mask: torch.Tensor) -> np.ndarray:
    """(H, W) uint8 per-pixel |image1 - warped|, mean over channels, 99th percentile over the mask -> 255.

    Black outside the mask. Where the 99th percentile is 0 the largest error maps to 255 instead.
    """
    error = (image1 - warped).abs().mean(0).numpy()
    inside = mask.numpy()
    error = np.where(inside, error, 0.0)
    top = float(np.percentile(error[inside], 99)) if inside.any() else 0.0
    top = top if top > 0 else (float(error.max()) if error.max() > 0 else 1.0)
    return np.round(np.clip(error / top, 0, 1) * 255).astype(np.uint8)


def cmd_validate(args) -> int:
    from torchflow.evaluation.validate import backward_warp, nrmse
    from torchflow.io.atomic import write_bytes_atomic
    from torchflow.io.png import write_png
    from torchflow.viz import flow_to_color

    image1_path = _existing_file(args.image1, "IMAGE1")
    image2_path = _existing_file(args.image2, "IMAGE2")
    flow_path = _existing_file(args.flow, "FLOW")
    out = args.out
    flow, valid = _read_flow(flow_path)
    height, width = flow.shape[-2:]
    image1, image2 = _read_image(image1_path), _read_image(image2_path)
    for role, path, image in (("IMAGE1", image1_path, image1), ("IMAGE2", image2_path, image2)):
        if image.shape[-2:] != flow.shape[-2:]:
            raise UserError(
                f"{role} {path} is {image.shape[2]}x{image.shape[1]} but FLOW {flow_path} is {width}x{height}"
            )
    if image1.shape[0] != image2.shape[0]:
        kinds = {1: "grey", 3: "colour"}
        raise UserError(
            f"IMAGE1 {image1_path} is {kinds[image1.shape[0]]} but IMAGE2 {image2_path} is "
            f"{kinds[image2.shape[0]]}"
        )
    warped, mask = backward_warp(image2, flow, valid)
    score = nrmse(image1, warped, mask)
    pixels = int(mask.sum())
    if pixels == 0:
        raise UserError(
            f"FLOW {flow_path}: no pixel of IMAGE1 has a warp (every vector is unknown or leads outside "
            "IMAGE2), so there is no NRMSE to report"
        )
    fraction = pixels / (height * width)
    line = (
        f"NRMSE {score:.6f} over {pixels} pixels ({fraction * 100:.1f}% of {width}x{height} have a warp); "
        f"image1 {image1_path}, image2 {image2_path}, flow {flow_path}"
    )
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        warped_8bit = np.round(warped.clamp(0, 1).numpy() * 255).astype(np.uint8)  # C×H×W
        write_png(
            out / "warped.png",
            warped_8bit[0] if warped_8bit.shape[0] == 1 else warped_8bit.transpose(1, 2, 0),
        )
        write_png(out / "error.png", _error_image(image1, warped, mask))
        write_png(out / "flow_color.png", flow_to_color(flow, valid=valid).permute(1, 2, 0).numpy())
        metrics = {
            "nrmse": score if math.isfinite(score) else None,  # JSON has no NaN
            "pixels": pixels,
            "fraction": fraction,
            "image1": str(image1_path),
            "image2": str(image2_path),
            "flow": str(flow_path),
        }
        write_bytes_atomic(out / "metrics.json", (json.dumps(metrics, indent=2) + "\n").encode())
        line += f"; wrote warped.png, error.png, flow_color.png, metrics.json to {out}"
    print(line)
    return 0


def cmd_evaluate(args) -> int:
    from torchflow.evaluation import evaluate
    from torchflow.methods import get_method

    if args.factors is not None:
        if args.data is not None or args.stereo_methods is not None:
            raise UserError(
                "--factors renders its own pairs; it cannot be combined with --data or --stereo-methods"
            )
        return _evaluate_factors(args)
    args.size = getattr(args, "size", evaluate.DEFAULT_SIZE)
    args.methods = args.methods or EVALUATE_METHODS
    names = [n.strip() for n in args.methods.split(",") if n.strip()]
    if not names:
        raise UserError("--methods is empty; give comma-separated names such as tvl1,horn-schunck")
    methods = [get_method(name) for name in names]
    for method in methods:
        missing = method.missing()
        if missing:
            raise UserError(f'method {method.name} needs {", ".join(missing)}: pip install -e ".[eval]"')
    stereo_methods = _stereo_methods(args.stereo_methods)
    if not args.baseline > 0:
        raise UserError(f"--baseline must be > 0 metres, got {args.baseline}")
    for name in ("pairs_per_sequence", "limit"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise UserError(f"--{name.replace('_', '-')} must be >= 1")
    if args.data is not None:
        return _evaluate_data(args, methods, stereo_methods)
    preset = evaluate.PRESETS[args.preset]
    sequences = args.sequences.split(",") if args.sequences else list(preset)
    unknown = [s for s in sequences if s not in preset]
    if unknown:
        raise UserError(
            f"unknown --sequences {','.join(unknown)}; choose {args.preset} sequences such as S1T1"
        )
    height, width = args.size
    rows = evaluate.evaluate(
        methods, sequences, pairs_per_sequence=args.pairs_per_sequence, limit=args.limit, size=args.size,
        device=args.device, radius=args.boundary_radius, progress=not args.no_progress,
    )  # fmt: skip
    written = evaluate.write_report(rows, args.out, size=args.size)
    print((Path(args.out) / "table3.md").read_text(), end="")
    pairs = len({(r["sequence"], r["pair"]) for r in rows})
    failures, runs = [row["error"] for row in rows if row["error"]], len(rows)
    if stereo_methods:
        from torchflow.evaluation import stereo

        stereo_rows = stereo.evaluate_stereo(
            stereo_methods, methods, sequences, baseline=args.baseline,
            pairs_per_sequence=args.pairs_per_sequence, limit=args.limit, size=args.size,
            device=args.device, progress=not args.no_progress,
        )  # fmt: skip
        stereo_pairs = len({(r["sequence"], r["pair"]) for r in stereo_rows})
        description = (
            f"Stereo versions of the paper's sequences (baseline {args.baseline:g} m) at {width}x{height}, "
            f"{stereo_pairs} pair{'s' if stereo_pairs != 1 else ''}"
        )
        written += stereo.write_stereo_report(stereo_rows, args.out, description)
        print()
        print((Path(args.out) / "stereo.md").read_text(), end="")
        failures += [row["error"] for row in stereo_rows if row["error"]]
        runs += len(stereo_rows)
    stereo_note = f" and {len(stereo_methods)} stereo methods" if stereo_methods else ""
    print(
        f"evaluated {len(methods)} methods{stereo_note} on {pairs} pairs at {width}x{height}; "
        f"wrote {', '.join(written)} to {args.out}"
    )
    return _report_failures(failures, runs, args.out)


def _report_failures(failures: list[str], runs: int, out) -> int:
    for line in failures:  # shown as they happened too, but a long run's progress scrolls them away
        print(f"torchflow evaluate: {line}", file=sys.stderr)
    if failures:
        print(
            f"torchflow evaluate: {len(failures)} of {runs} runs failed; the report in {out} holds every "
            "other result",
            file=sys.stderr,
        )
        return 1
    return 0


def _stereo_methods(text: str | None) -> list:
    """The stereo methods of --stereo-methods (None: none), their modules checked."""
    from torchflow.methods import get_stereo_method

    if text is None:
        return []
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise UserError("--stereo-methods is empty; give comma-separated names such as sgbm,bm")
    methods = [get_stereo_method(name) for name in names]
    for method in methods:
        missing = method.missing()
        if missing:
            raise UserError(
                f'stereo method {method.name} needs {", ".join(missing)}: pip install -e ".[eval]"'
            )
    return methods


def _evaluate_data(args, methods: list, stereo_methods: list) -> int:
    """`evaluate --data DIR`: the flow methods (and stereo methods where the folder has the truth) on the
    pairs of a folder FlowFolderDataset reads."""
    from torchflow.data.flow_folder import FlowFolderDataset
    from torchflow.evaluation import folder, stereo

    if args.sequences is not None:
        raise UserError("--sequences chooses rendered sequences; with --data every pair of DIR is evaluated")
    root = Path(args.data)
    if not root.is_dir():
        raise UserError(f"--data {root}: no such folder")
    dataset = FlowFolderDataset(root)
    rows = folder.evaluate_folder(
        methods, dataset, limit=args.limit, device=args.device, radius=args.boundary_radius,
        progress=not args.no_progress,
    )  # fmt: skip
    written = folder.write_folder_report(rows, args.out, str(root))
    print((Path(args.out) / "folder.md").read_text(), end="")
    failures, runs = [row["error"] for row in rows if row["error"]], len(rows)
    if stereo_methods:
        pairs = folder.folder_stereo_pairs(dataset, limit=args.limit, device=args.device)
        if not pairs:
            print(
                f"torchflow evaluate: {root} holds no stereo truth (right images and disparity at t and "
                "t + 1 read back by FlowFolderDataset); evaluated flow methods only",
                file=sys.stderr,
            )
        else:
            stereo_rows = stereo.score_stereo_pairs(
                pairs, stereo_methods, methods, total=len(pairs), progress=not args.no_progress
            )
            written += stereo.write_stereo_report(stereo_rows, args.out, f"{len(pairs)} pairs of {root}")
            print()
            print((Path(args.out) / "stereo.md").read_text(), end="")
            failures += [row["error"] for row in stereo_rows if row["error"]]
            runs += len(stereo_rows)
    pairs_read = len({(r["sequence"], r["pair"]) for r in rows})
    print(
        f"evaluated {len(methods)} methods on {pairs_read} pairs of {root}; "
        f"wrote {', '.join(written)} to {args.out}"
    )
    return _report_failures(failures, runs, args.out)


EVALUATE_METHODS = "tvl1,dis,farneback,horn-schunck"


class _Given(argparse.Action):
    """Stores the value and notes that the option was given (`<dest>_given`), for mode-dependent defaults."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        setattr(namespace, f"{self.dest}_given", True)


def _evaluate_factors(args) -> int:
    """`evaluate --factors`: each method's error against each factor's strength (evaluation.factors)."""
    from torchflow.evaluation import factors as study
    from torchflow.methods import get_method
    from torchflow.scene.presets import PAPER_SEQUENCES

    size = getattr(args, "size", study.DEFAULT_SIZE)
    names = [n.strip() for n in (args.methods or ",".join(study.DEFAULT_METHODS)).split(",") if n.strip()]
    if not names:
        raise UserError("--methods is empty; give comma-separated names such as dis,horn-schunck")
    methods = [get_method(name) for name in names]
    for method in methods:
        missing = method.missing()
        if missing:
            raise UserError(f'method {method.name} needs {", ".join(missing)}: pip install -e ".[eval]"')
    factors = (
        None
        if args.factors == "all"
        else _names(
            args.factors, study.FACTOR_STUDY, "--factors", "factors such as " + ",".join(study.FACTOR_STUDY)
        )
    )
    sequences = (
        study.DEFAULT_SEQUENCES
        if args.sequences is None
        else _names(args.sequences, PAPER_SEQUENCES, "--sequences", PAPER_HINT)
    )
    pairs = (
        args.pairs_per_sequence if getattr(args, "pairs_per_sequence_given", False) else study.DEFAULT_PAIRS
    )
    if pairs < 1:
        raise UserError("--pairs-per-sequence must be >= 1")
    rows = study.factor_study(
        methods, sequences, factors, pairs_per_sequence=pairs, size=size, device=args.device,
        radius=args.boundary_radius, progress=not args.no_progress,
    )  # fmt: skip
    written = study.write_factor_report(rows, args.out, size=size)
    print((Path(args.out) / "factors.md").read_text(), end="")
    height, width = size
    print(f"studied {len(methods)} methods at {width}x{height}; wrote {', '.join(written)} to {args.out}")
    failures = [row["error"] for row in rows if row["error"]]
    for line in failures:
        print(f"torchflow evaluate: {line}", file=sys.stderr)
    return 1 if failures else 0


def cmd_export(args) -> int:
    from torchflow.data import export, export_outputs

    def names(text: str | None, option: str) -> list[str] | None:
        if text is None:
            return None
        items = [n.strip() for n in text.split(",") if n.strip()]
        if not items:
            raise UserError(f"{option} is empty; give comma-separated names")
        return items

    if args.preset == "random":
        if args.sequences is not None:
            raise UserError(
                "--sequences applies only to --preset paper; --preset random takes --count, --seed"
            )
        if args.count is None:
            raise UserError("--preset random needs --count N, the number of pairs")
        sequences, chosen = None, f"{args.count} random scenes (seed {args.seed or 0})"
    else:
        if args.count is not None or args.seed is not None:
            raise UserError("--count and --seed apply only to --preset random")
        sequences = export.parse_sequences(names(args.sequences, "--sequences"))
        chosen = f"{len(sequences)} sequences"
    formats = export.parse_formats(names(args.formats, "--formats"))
    outputs = export_outputs.parse_outputs(names(args.outputs, "--outputs") or [])
    shard = export.parse_shard(args.shard)
    height, width = args.size
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    if args.baseline is not None and not 0 < args.baseline < math.inf:
        raise UserError(f"--baseline {args.baseline}: give a positive number of metres, e.g. 0.54")
    if args.baseline is None and set(outputs) & export_outputs.STEREO_EXPORTS:
        stereo = ",".join(n for n in outputs if n in export_outputs.STEREO_EXPORTS)
        raise UserError(f"--outputs {stereo} need a stereo camera: give --baseline (metres, e.g. 0.54)")
    random = {"count": args.count, "seed": args.seed or 0} if args.preset == "random" else {}
    stats = export.export(
        out, sequences, formats=formats, size=args.size, shard=shard, resume=args.resume,
        supersample=args.supersample, step=args.step, outputs=outputs, baseline=args.baseline,
        preset=args.preset, **random, device=args.device, progress=not args.no_progress,
    )  # fmt: skip
    removed = f", removed {stats['removed']} temporary files of a killed export" if stats["removed"] else ""
    step = f" (frames k, k + {args.step})" if args.step != 1 else ""
    print(
        f"exported {stats['pairs']} pairs{step} of {chosen} at {width}x{height} "
        f"(shard {shard[0]}/{shard[1]}): rendered {stats['rendered']} pairs, wrote {stats['written']} files, "
        f"skipped {stats['skipped']} existing{removed}; manifest {stats['manifest']}"
    )
    return 0


def _add_validate(sub) -> None:
    validate = _command(
        sub, "validate", "back-warp IMAGE2 onto IMAGE1 with FLOW; report the NRMSE where the warp exists",
        cmd_validate,
    )  # fmt: skip
    validate.add_argument("image1", metavar="IMAGE1", help="frame t, PNG (8- or 16-bit grey, RGB or RGBA)")
    validate.add_argument("image2", metavar="IMAGE2", help="frame t + 1, PNG like IMAGE1")
    validate.add_argument(
        "flow",
        metavar="FLOW",
        help="forward flow t -> t + 1: Middlebury .flo, KITTI flow .png or .exr (u, v)",
    )
    validate.add_argument(
        "--out", default=None, metavar="DIR",
        help="folder (created) for warped.png, error.png, flow_color.png and metrics.json",
    )  # fmt: skip


def _add_evaluate(sub) -> None:
    from torchflow.evaluation.evaluate import evaluate as run_evaluation

    evaluate = _command(
        sub, "evaluate",
        "run flow methods on the paper's sequences: Table 3 (AAE, EPE), metrics per sequence, run time",
        cmd_evaluate,
    )  # fmt: skip
    from torchflow.evaluation.factors import DEFAULT_METHODS, DEFAULT_SEQUENCES, FACTOR_STUDY
    from torchflow.scene.presets import KITTI_BASELINE

    evaluate.add_argument(
        "--methods", default=None,
        help="comma-separated: registered names (torchflow.methods), package.module:function (found from "
        f"the current folder first, as python -m finds modules) or path/to/file.py:function (default "
        f"{EVALUATE_METHODS}; with --factors {','.join(DEFAULT_METHODS)})",
    )  # fmt: skip
    evaluate.add_argument("--preset", default="paper", choices=["paper"], help="the sequences to choose from")
    evaluate.add_argument(
        "--sequences", default=None,
        help="comma-separated subset, e.g. S1T1,complex-S4T4 (default: all 32; with --factors "
        f"{','.join(DEFAULT_SEQUENCES)})",
    )  # fmt: skip
    evaluate.add_argument(
        "--pairs-per-sequence", type=int, default=library_default(run_evaluation, "pairs_per_sequence"),
        action=_Given, metavar="N", help="the first N pairs of each sequence (1 with --factors unless given)",
    )  # fmt: skip
    evaluate.add_argument("--limit", type=int, default=None, metavar="N", help="at most N pairs in all")
    evaluate.add_argument(
        "--size", default=argparse.SUPPRESS, metavar="WxH",
        help="frame width x height in pixels (default 640x480; with --factors 160x120)",
    )  # fmt: skip
    evaluate.add_argument(
        "--factors", nargs="?", const="all", default=None, metavar="NAMES",
        help="instead of Table 3: each method's EPE, AAE and Fl-all and the back-warp NRMSE against the "
        f"strength of each factor (comma-separated, default all: {','.join(FACTOR_STUDY)}), on the same "
        "pairs; writes factors.md, factors.csv, factors_summary.csv and factors.png to --out",
    )  # fmt: skip
    evaluate.add_argument(
        "--boundary-radius", type=int, default=3, metavar="R", help="occlusion-boundary region radius in px"
    )
    evaluate.add_argument(
        "--stereo-methods", default=None, metavar="NAMES",
        help="comma-separated stereo methods (torchflow.methods' stereo registry: sgbm, bm; or "
        "package.module:function, path/to/file.py:function), each scored with every flow method of "
        "--methods on stereo versions of the sequences: KITTI 2015 D1, D2, Fl, SF outliers in stereo.md, "
        "stereo.csv, stereo_pairs.csv (default: none)",
    )  # fmt: skip
    evaluate.add_argument(
        "--baseline", type=float, default=KITTI_BASELINE, metavar="M",
        help="stereo rig baseline in metres for --stereo-methods (the default is KITTI's)",
    )  # fmt: skip
    evaluate.add_argument(
        "--data", default=None, metavar="DIR",
        help="evaluate on the pairs of a folder torchflow.data.FlowFolderDataset reads (a torchflow export "
        "or MPI Sintel) instead of rendering: folder.md, folder.csv, folder_pairs.csv; stereo methods too "
        "where the folder holds right images and disparity",
    )  # fmt: skip
    evaluate.add_argument("--out", default="out/evaluate", metavar="DIR", help="output folder (created)")
    _add_device(evaluate)
    _add_progress(evaluate)


def _add_export(sub) -> None:
    from torchflow.data.export import export as run_export
    from torchflow.data.export_outputs import EXTRA_OUTPUTS

    export = _command(
        sub, "export",
        "render paper sequences or random scenes to a Sintel-style folder: images, flow, depth, masks, ids, "
        "cameras, and stereo, 3D and semantic files with --outputs",
        cmd_export,
    )  # fmt: skip
    export.add_argument(
        "--preset", default="paper", choices=["paper", "random"],
        help="paper: the sequences to choose from; random: --count scenes of the dataset's random preset",
    )  # fmt: skip
    export.add_argument(
        "--count", type=int, default=None, metavar="N", help="--preset random: the number of pairs"
    )
    export.add_argument(
        "--seed", type=int, default=None, metavar="S", help="--preset random: the dataset seed (default 0)"
    )
    export.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    export.add_argument(
        "--sequences", default=None, help="comma-separated subset, e.g. S1T1,complex-S4T4 (default: all 32)"
    )
    export.add_argument(
        "--formats", default="png,flo,kitti,exr",
        help="flow formats: png (colour wheel, flow_viz/), flo (flow/), kitti (flow_kitti/), exr (flow_exr/)",
    )  # fmt: skip
    export.add_argument(
        "--outputs", default=None, metavar="LIST",
        help="comma-separated files to add to every pair: " + ",".join(EXTRA_OUTPUTS)
        + " (disparity, disparity_next, disparity_mask and image_right need --baseline)",
    )  # fmt: skip
    export.add_argument(
        "--baseline", type=float, default=None, metavar="M",
        help="stereo baseline in metres (recorded in settings.json); default a mono camera",
    )  # fmt: skip
    _add_size(export)
    export.add_argument(
        "--shard",
        default="0/1",
        metavar="I/N",
        help="export only the I-th of N equal runs of consecutive pairs",
    )
    export.add_argument("--resume", action="store_true", help="skip files that already exist (complete)")
    export.add_argument(
        "--supersample", type=int, default=library_default(run_export, "supersample"), choices=[1, 2, 4],
        help="image supersampling factor",
    )  # fmt: skip
    export.add_argument(
        "--step", type=int, default=library_default(run_export, "step"), metavar="K",
        help="pair k is frames k and k + K: flow and masks from one to the other directly",
    )  # fmt: skip
    _add_device(export)
    _add_progress(export)
