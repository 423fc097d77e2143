"""The `torchflow` command: demo, bench, info, validate, evaluate, export.

Exit status: 0 when the job is done; 1 when it fails (the traceback is printed); 2 for a mistake in what
was asked (one line `torchflow COMMAND: error: ...` on stderr, raised as `torchflow.errors.UserError`);
130 when interrupted (Ctrl-C). docs/cli.md describes every command.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import sys
from pathlib import Path

import numpy as np
import torch

from torchflow.errors import UserError

PAPER_HINT = "paper sequences such as S1T1,complex-S4T4"


def parse_size(text: str) -> tuple[int, int]:
    """`--size` text "WIDTHxHEIGHT" (e.g. 640x480) -> (height, width), or a UserError naming --size."""
    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise UserError(f"--size {text}: expected WIDTHxHEIGHT such as 640x480") from None
    if width < 8 or height < 8:
        raise UserError(f"--size {text}: width and height must be >= 8")
    return height, width


def parse_device(text: str) -> str:
    """`--device` text -> a torch device name that exists here (cpu, cuda, cuda:N, mps), or a UserError."""
    try:
        device = torch.device(text)
    except RuntimeError:
        raise UserError(f"--device {text}: not a torch device; expected cpu, cuda or cuda:N") from None
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise UserError(f"--device {text}: CUDA is not available here")
        if device.index is not None and device.index >= count:
            raise UserError(
                f"--device {text}: there are {count} CUDA devices here, cuda:0 to cuda:{count - 1}"
            )
    elif device.type == "mps":
        if not torch.backends.mps.is_available():
            raise UserError(f"--device {text}: MPS is not available here")
    elif device.type != "cpu":
        raise UserError(f"--device {text}: torchflow renders on cpu, cuda or mps")
    return str(device)


def check_out(text: str) -> Path:
    """`--out` text -> a Path to a folder that can be created and written into, or a UserError.

    The folder need not exist; but it must not be a file nor lie under one, and the nearest folder of its
    path that exists must be writable (by its permissions and by its file system). Nothing is created, so
    a command that stops at a later mistake leaves no empty folder behind.
    """
    out = Path(text)
    for path in (out, *out.parents):
        if not (path.exists() or path.is_symlink()):
            continue
        if not path.is_dir():
            problem = "exists and is not a folder" if path == out else f"{path} is a file, not a folder"
            raise UserError(f"--out {text}: {problem}")
        if not os.access(path, os.W_OK | os.X_OK):
            raise UserError(f"--out {text}: cannot write into {path} (read-only or permission denied)")
        break
    return out


def _check_counts(args) -> None:
    """A UserError for a count option below its least value (--repeats 0, --workers -1, ...)."""
    for name, least in (("repeats", 1), ("batch_size", 1), ("workers", 0)):
        value = getattr(args, name, least)
        if value < least:
            raise UserError(f"--{name.replace('_', '-')} {value}: must be >= {least}")


def _names(text: str, allowed, option: str, hint: str) -> list[str]:
    """Comma-separated `text` of `option` -> its names, each one of `allowed`; a UserError otherwise."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise UserError(f"{option} is empty; give comma-separated {hint}")
    unknown = [name for name in names if name not in allowed]
    if unknown:
        raise UserError(f"unknown {option} {','.join(unknown)}; choose {hint}")
    return names


def _numbers(text: str, option: str, kind: type) -> list:
    """Comma-separated numbers of `option` as `kind`, or a UserError."""
    try:
        return [kind(item) for item in text.split(",")]
    except ValueError:
        raise UserError(f"{option} {text}: expected comma-separated numbers") from None


def library_default(function, parameter: str):
    """The default value of `parameter` in `function`'s signature, so that a flag shows the library's own."""
    return inspect.signature(function).parameters[parameter].default


def cmd_demo(args) -> int:
    from torchflow.tools.demo import write_demo

    write_demo(args.out, size=args.size, device=args.device)
    return 0


def cmd_bench_raster(args) -> int:
    from torchflow.tools import bench

    cases = _names(args.cases, bench.RASTER_CASES, "--cases", ",".join(bench.RASTER_CASES))
    bench.bench_raster(cases, args.repeats, args.device, with_open3d=not args.no_open3d, size=args.size)
    return 0


def cmd_bench_flow(args) -> int:
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools import bench

    if not 0 < args.baseline < float("inf"):
        raise UserError(f"--baseline {args.baseline}: must be a positive number of metres")
    bench.bench_flow(_names(args.cases, PAPER_SEQUENCES, "--cases", PAPER_HINT), args.repeats, args.device,
                     size=args.size, baseline=args.baseline)  # fmt: skip
    return 0


def cmd_bench_silhouettes(args) -> int:
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools import bench

    cases = _names(args.cases, PAPER_SEQUENCES, "--cases", PAPER_HINT)
    bench.bench_silhouettes(cases, args.repeats, args.device, size=args.size)
    return 0


def cmd_bench_images(args) -> int:
    from torchflow.render.image import SUPERSAMPLE_MODES
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools import bench

    cases = _names(args.cases, PAPER_SEQUENCES, "--cases", PAPER_HINT)
    supersamples = _numbers(args.supersample, "--supersample", int)
    sigmas = _numbers(args.blur, "--blur", float)
    modes = _names(args.mode, SUPERSAMPLE_MODES, "--mode", "adaptive,full")
    if args.all_pairs:
        if len(supersamples) != 1 or len(sigmas) != 1:
            raise UserError(
                f"--all-pairs takes one --supersample and one --blur value, got --supersample "
                f"{args.supersample} and --blur {args.blur}"
            )
        bench.bench_images_all_pairs(cases, supersamples[0], sigmas[0], args.device, size=args.size,
                                     modes=modes)  # fmt: skip
    else:
        bench.bench_images(cases, supersamples, sigmas, args.repeats, args.device, size=args.size,
                           modes=modes)  # fmt: skip
    return 0


def cmd_bench_dataset(args) -> int:
    from torchflow.tools import bench_loader

    bench_loader.bench_dataset(args.preset, args.supersample, args.repeats, batch_size=args.batch_size,
                               workers=args.workers, size=args.size)  # fmt: skip
    return 0


def cmd_bench_export(args) -> int:
    from torchflow.data.export import parse_formats
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools.bench_export import bench_export

    cases = _names(args.cases, PAPER_SEQUENCES, "--cases", PAPER_HINT)
    formats = parse_formats([name.strip() for name in args.formats.split(",") if name.strip()])
    bench_export(cases, formats, args.supersample, args.repeats, args.device, size=args.size)
    return 0


def cmd_bench_factors(args) -> int:
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools.bench_factors import FACTORS, bench_factors

    cases = _names(args.cases, PAPER_SEQUENCES, "--cases", PAPER_HINT)
    factors = _names(args.factors, FACTORS, "--factors", ",".join(FACTORS))
    bench_factors(cases, factors, args.repeats, args.device, size=args.size, supersample=args.supersample)
    return 0


def cmd_bench_accuracy(args) -> int:
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools.accuracy import accuracy_report

    sequences = _names(args.cases, PAPER_SEQUENCES, "--cases", PAPER_HINT)
    accuracy_report(args.out, sequences=sequences, repeats=args.repeats, quick=args.quick)
    return 0


def cmd_info(args) -> int:
    import importlib.util

    import torchflow

    extras = {name: importlib.util.find_spec(name) is not None for name in ("open3d", "cv2", "matplotlib")}
    print(f"torchflow {torchflow.__version__}, torch {torch.__version__}")
    print(f"cuda available: {torch.cuda.is_available()}; torch threads: {torch.get_num_threads()}")
    print("optional extras: " + ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in extras.items()))
    return 0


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
    preset = evaluate.PRESETS[args.preset]
    sequences = args.sequences.split(",") if args.sequences else list(preset)
    unknown = [s for s in sequences if s not in preset]
    if unknown:
        raise UserError(
            f"unknown --sequences {','.join(unknown)}; choose {args.preset} sequences such as S1T1"
        )
    for name in ("pairs_per_sequence", "limit"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise UserError(f"--{name.replace('_', '-')} must be >= 1")
    height, width = args.size
    rows = evaluate.evaluate(
        methods, sequences, pairs_per_sequence=args.pairs_per_sequence, limit=args.limit, size=args.size,
        device=args.device, radius=args.boundary_radius, progress=not args.no_progress,
    )  # fmt: skip
    written = evaluate.write_report(rows, args.out, size=args.size)
    print((Path(args.out) / "table3.md").read_text(), end="")
    pairs = len({(r["sequence"], r["pair"]) for r in rows})
    print(
        f"evaluated {len(methods)} methods on {pairs} pairs at {width}x{height}; "
        f"wrote {', '.join(written)} to {args.out}"
    )
    failures = [row["error"] for row in rows if row["error"]]
    for line in failures:  # shown as they happened too, but a long run's progress scrolls them away
        print(f"torchflow evaluate: {line}", file=sys.stderr)
    if failures:
        print(
            f"torchflow evaluate: {len(failures)} of {len(rows)} runs failed; the report in {args.out} "
            "holds every other result",
            file=sys.stderr,
        )
        return 1
    return 0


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
    from torchflow.data import export

    def names(text: str | None, option: str) -> list[str] | None:
        if text is None:
            return None
        items = [n.strip() for n in text.split(",") if n.strip()]
        if not items:
            raise UserError(f"{option} is empty; give comma-separated names")
        return items

    sequences = export.parse_sequences(names(args.sequences, "--sequences"))
    formats = export.parse_formats(names(args.formats, "--formats"))
    shard = export.parse_shard(args.shard)
    height, width = args.size
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    stats = export.export(
        out, sequences, formats=formats, size=args.size, shard=shard, resume=args.resume,
        supersample=args.supersample, step=args.step, device=args.device, progress=not args.no_progress,
    )  # fmt: skip
    removed = f", removed {stats['removed']} temporary files of a killed export" if stats["removed"] else ""
    step = f" (frames k, k + {args.step})" if args.step != 1 else ""
    print(
        f"exported {stats['pairs']} pairs{step} of {len(sequences)} sequences at {width}x{height} "
        f"(shard {shard[0]}/{shard[1]}): rendered {stats['rendered']} pairs, wrote {stats['written']} files, "
        f"skipped {stats['skipped']} existing{removed}; manifest {stats['manifest']}"
    )
    return 0


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Help that shows each option's default, except where there is none to show (unset, a switch off)."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


def _command(sub, name: str, summary: str, func=None) -> argparse.ArgumentParser:
    """A subcommand parser whose help line and description are `summary`, running `func`."""
    parser = sub.add_parser(name, help=summary, description=summary, formatter_class=HelpFormatter)
    if func is not None:
        parser.set_defaults(func=func, prog=parser.prog)
    return parser


def _add_size(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--size", default="640x480", metavar="WxH", help="frame width x height in pixels")


def _add_device(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--device", default="cpu", help="torch device to render on: cpu, cuda, cuda:N or mps")


def _add_repeats(parser: argparse.ArgumentParser, default: int, what: str = "timed runs per case") -> None:
    parser.add_argument("--repeats", type=int, default=default, metavar="N", help=what)


def _add_cases(parser: argparse.ArgumentParser, default, what: str) -> None:
    parser.add_argument("--cases", default=",".join(default), help=f"comma-separated {what}")


def _add_progress(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def _add_demo(sub) -> None:
    demo = _command(
        sub, "demo",
        "render the demo driving view (depth, object ids) and complex-S4T4 pair 0 (frames, flow, NRMSE)",
        cmd_demo,
    )  # fmt: skip
    demo.add_argument("--out", default="out/demo", metavar="DIR", help="output folder (created)")
    _add_size(demo)
    _add_device(demo)


def _add_bench_raster(sub) -> None:
    from torchflow.tools.bench import RASTER_CASES

    raster = _command(
        sub, "raster", "time the rasteriser on the demo view, subdivided to more triangles", cmd_bench_raster
    )
    _add_cases(raster, RASTER_CASES, "triangle counts of the demo view")
    _add_repeats(raster, 20)
    _add_size(raster)
    _add_device(raster)
    raster.add_argument("--no-open3d", action="store_true", help="skip the Open3D peer even if installed")


def _add_bench_flow(sub) -> None:
    from torchflow.scene.presets import KITTI_BASELINE
    from torchflow.tools.bench import FLOW_CASES

    what = "time render_pair (flow, mask) on the first pair of paper sequences, mono and stereo"
    flow = _command(sub, "flow", what, cmd_bench_flow)
    _add_cases(flow, FLOW_CASES, "paper sequences")
    _add_repeats(flow, 20)
    _add_size(flow)
    _add_device(flow)
    flow.add_argument("--baseline", type=float, default=KITTI_BASELINE, metavar="M",
                      help="stereo baseline of the stereo pair, metres")  # fmt: skip


def _add_bench_silhouettes(sub) -> None:
    from torchflow.tools.bench import FLOW_CASES

    silhouettes = _command(
        sub, "silhouettes", "time the antialias (silhouette gradient) pass on frame 0 of paper sequences",
        cmd_bench_silhouettes,
    )  # fmt: skip
    _add_cases(silhouettes, FLOW_CASES, "paper sequences")
    _add_repeats(silhouettes, 20)
    _add_size(silhouettes)
    _add_device(silhouettes)


def _add_bench_images(sub) -> None:
    from torchflow.tools.bench import IMAGE_CASES

    images = _command(
        sub, "images", "back-warp NRMSE and ms per pair for each image supersampling factor and blur",
        cmd_bench_images,
    )  # fmt: skip
    _add_cases(images, IMAGE_CASES, "paper sequences")
    images.add_argument("--supersample", default="1,2,4", metavar="K,...", help="supersampling factors")
    images.add_argument("--blur", default="0,0.8", metavar="SIGMA,...", help="Gaussian blur sigmas in pixels")
    images.add_argument(
        "--mode", default="adaptive,full", metavar="MODE,...",
        help="supersampling modes for k > 1: adaptive (only where a pixel holds a change of surface), full",
    )  # fmt: skip
    images.add_argument(
        "--all-pairs", action="store_true",
        help="mean NRMSE over every pair of each sequence (one --supersample, one --blur; --repeats unused)",
    )  # fmt: skip
    _add_repeats(images, 3, "timed runs per setting")
    _add_size(images)
    _add_device(images)


def _add_bench_dataset(sub) -> None:
    from torchflow.data.dataset import SyntheticDrivingDataset
    from torchflow.tools.bench_loader import CLIP

    dataset = _command(
        sub, "dataset", "pairs/s of SyntheticDrivingDataset through a DataLoader and on one thread alone; "
        f"in the same run at supersample 1, full supersample 2 and in clips of {CLIP} frames",
        cmd_bench_dataset,
    )  # fmt: skip
    dataset.add_argument(
        "--preset", default=library_default(SyntheticDrivingDataset, "preset"), choices=["paper", "random"],
        help="the dataset's preset",
    )  # fmt: skip
    dataset.add_argument(
        "--supersample", type=int, default=library_default(SyntheticDrivingDataset, "supersample"),
        choices=[1, 2, 4],
        help="image supersampling of the default figures and of the clips (SyntheticDrivingDataset's own)",
    )  # fmt: skip
    _add_repeats(dataset, 20, "timed batches")
    dataset.add_argument("--batch-size", type=int, default=4, metavar="N", help="pairs (or clips) per batch")
    dataset.add_argument("--workers", type=int, default=2, metavar="N", help="DataLoader worker processes")
    _add_size(dataset)


def _add_bench_export(sub) -> None:
    from torchflow.data.export import FLOW_FORMATS
    from torchflow.data.export import export as run_export
    from torchflow.tools.bench_export import CASES

    export = _command(
        sub, "export", "time the export of whole paper sequences against rendering their pairs one by one",
        cmd_bench_export,
    )  # fmt: skip
    _add_cases(export, CASES, "paper sequences")
    formats = ",".join(FLOW_FORMATS)
    export.add_argument("--formats", default=formats, help=f"comma-separated flow formats, from {formats}")
    export.add_argument(
        "--supersample", type=int, default=library_default(run_export, "supersample"), choices=[1, 2, 4],
        help="image supersampling factor (the export's own default)",
    )  # fmt: skip
    _add_repeats(export, 3, "rounds, each timing the three ways once")
    _add_size(export)
    _add_device(export)


def _add_bench_factors(sub) -> None:
    from torchflow.tools.bench_factors import CASES, FACTORS, bench_factors

    factors = _command(
        sub, "factors",
        "time a pair with image-formation factors on (blur, fog, light, sensor) beside the plain pair",
        cmd_bench_factors,
    )  # fmt: skip
    _add_cases(factors, CASES, "paper sequences")
    factors.add_argument(
        "--factors", default=",".join(FACTORS), metavar="NAME,...",
        help=f"factors at their default strength, from {','.join(FACTORS)}",
    )  # fmt: skip
    factors.add_argument(
        "--supersample", type=int, default=library_default(bench_factors, "supersample"), choices=[1, 2, 4],
        help="image supersampling factor",
    )  # fmt: skip
    _add_repeats(factors, 3, "rounds, each timing the plain pair and every factor once")
    _add_size(factors)
    _add_device(factors)


def _add_bench_accuracy(sub) -> None:
    from torchflow.tools.accuracy import accuracy_report

    accuracy = _command(
        sub, "accuracy", "report ground-truth error against run time over precision, supersampling, "
        "resolution and occlusion tolerance", cmd_bench_accuracy,
    )  # fmt: skip
    _add_cases(accuracy, library_default(accuracy_report, "sequences"), "paper sequences")
    _add_repeats(accuracy, 5, "timed runs per setting")
    accuracy.add_argument("--quick", action="store_true", help="leave out the 1280x960 setting")
    accuracy.add_argument(
        "--out", default="out/accuracy", metavar="DIR",
        help="folder (created) for accuracy.md, accuracy.csv and accuracy.png",
    )  # fmt: skip


def _add_bench(sub) -> None:
    bench = _command(
        sub, "bench", "benchmarks: raster, flow, silhouettes, images, dataset, export, factors, accuracy"
    )
    kinds = bench.add_subparsers(dest="what", required=True, metavar="BENCHMARK")
    for add in (_add_bench_raster, _add_bench_flow, _add_bench_silhouettes, _add_bench_images,
                _add_bench_dataset, _add_bench_export, _add_bench_factors, _add_bench_accuracy):  # fmt: skip
        add(kinds)


def _add_info(sub) -> None:
    _command(sub, "info", "print the version, CUDA availability, torch threads and optional extras", cmd_info)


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
    evaluate.add_argument("--out", default="out/evaluate", metavar="DIR", help="output folder (created)")
    _add_device(evaluate)
    _add_progress(evaluate)


def _add_export(sub) -> None:
    from torchflow.data.export import export as run_export

    export = _command(
        sub, "export",
        "render paper sequences to a Sintel-style folder: images, flow, depth, masks, ids, cameras",
        cmd_export,
    )  # fmt: skip
    export.add_argument("--preset", default="paper", choices=["paper"], help="the sequences to choose from")
    export.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    export.add_argument(
        "--sequences", default=None, help="comma-separated subset, e.g. S1T1,complex-S4T4 (default: all 32)"
    )
    export.add_argument(
        "--formats", default="png,flo,kitti,exr",
        help="flow formats: png (colour wheel, flow_viz/), flo (flow/), kitti (flow_kitti/), exr (flow_exr/)",
    )  # fmt: skip
    _add_size(export)
    export.add_argument(
        "--shard", default="0/1", metavar="I/N", help="export only the pairs whose global index %% N == I"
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="torchflow",
        description="Synthetic driving sequences with exact ground-truth optical flow.",
        epilog="exit status: 0 done, 1 the job failed (traceback), 2 a mistake in the command (one line), "
        "130 interrupted. Each command has its own --help; docs/cli.md describes them all.",
        formatter_class=HelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_demo, _add_bench, _add_info, _add_validate, _add_evaluate, _add_export):
        add(sub)
    return parser


def _check_arguments(args) -> None:
    """Turn --size, --device and --out into what the commands take, or raise a UserError naming the flag."""
    if hasattr(args, "size"):
        args.size = parse_size(args.size)
    if hasattr(args, "device"):
        args.device = parse_device(args.device)
    if getattr(args, "out", None) is not None:
        args.out = check_out(args.out)
    _check_counts(args)


def main(argv: list[str] | None = None) -> int:
    """Run the command line `argv` (default sys.argv[1:]); returns the exit status (module docstring)."""
    args = build_parser().parse_args(argv)
    try:
        _check_arguments(args)
        return args.func(args)
    except UserError as error:
        print(f"{args.prog}: error: {' '.join(str(error).splitlines())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{args.prog}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
