"""The `torchflow` command: demo, bench, info, validate, evaluate, export."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch

from torchflow.errors import UserError


def cmd_demo(args) -> int:
    from torchflow.tools.demo import write_demo

    write_demo(Path(args.out), (args.height, args.width), args.device)
    return 0


def _paper_cases(args, default) -> list[str]:
    """The paper sequences of --cases (default `default`); a UserError names unknown ones."""
    from torchflow.scene.presets import PAPER_SEQUENCES

    cases = args.cases.split(",") if args.cases else list(default)
    unknown = [c for c in cases if c not in PAPER_SEQUENCES]
    if unknown:
        raise UserError(f"unknown --cases {','.join(unknown)}; choose paper sequences such as S1T1")
    return cases


def cmd_bench(args) -> int:
    from torchflow.tools import bench, bench_loader

    if args.what == "raster":
        cases = args.cases.split(",") if args.cases else list(bench.RASTER_CASES)
        unknown = [c for c in cases if c not in bench.RASTER_CASES]
        if unknown:
            raise UserError(
                f"unknown --cases {','.join(unknown)}; choose from {','.join(bench.RASTER_CASES)}"
            )
        bench.bench_raster(cases, args.repeats, args.device, with_open3d=not args.no_open3d)
    elif args.what == "flow":
        cases = _paper_cases(args, bench.FLOW_CASES)
        bench.bench_flow(cases, args.repeats, args.device)
    elif args.what == "silhouettes":
        cases = _paper_cases(args, bench.FLOW_CASES)
        bench.bench_silhouettes(cases, args.repeats, args.device)
    elif args.what == "dataset":
        supersample = int(args.supersample.split(",")[0])
        bench_loader.bench_dataset("paper", supersample, max(1, args.repeats), batch_size=4, workers=2)
    elif args.what == "accuracy":
        from torchflow.tools.accuracy import accuracy_report

        sequences = _paper_cases(args, ("S1T1", "complex-S4T4"))
        accuracy_report(args.out, sequences=sequences, repeats=max(1, min(args.repeats, 5)), quick=args.quick)
    elif args.what == "images":
        cases = _paper_cases(args, bench.IMAGE_CASES)
        try:
            supersamples = [int(k) for k in args.supersample.split(",")]
            sigmas = [float(s) for s in args.blur.split(",")]
        except ValueError as error:
            raise UserError(f"--supersample and --blur take comma-separated numbers: {error}") from None
        if args.all_pairs:
            if len(supersamples) != 1 or len(sigmas) != 1:
                raise UserError("--all-pairs takes one --supersample and one --blur value")
            bench.bench_images_all_pairs(cases, supersamples[0], sigmas[0], args.device)
        else:
            bench.bench_images(cases, supersamples, sigmas, args.repeats, args.device)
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
    out = Path(args.out) if args.out is not None else None
    if out is not None and out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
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


def _parse_size(text: str) -> tuple[int, int]:
    """ "WIDTHxHEIGHT" (e.g. 640x480) -> (width, height), or a UserError."""
    parts = text.lower().split("x")
    try:
        width, height = (int(p) for p in parts)
    except ValueError:
        raise UserError(f"--size {text}: expected WIDTHxHEIGHT such as 640x480") from None
    if width < 8 or height < 8:
        raise UserError(f"--size {text}: width and height must be >= 8")
    return width, height


def cmd_evaluate(args) -> int:
    from torchflow.evaluation import evaluate
    from torchflow.methods import get_method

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
    size = _parse_size(args.size)
    rows = evaluate.evaluate(
        methods, sequences, pairs_per_sequence=args.pairs_per_sequence, limit=args.limit, size=size,
        device=args.device, radius=args.boundary_radius, progress=not args.no_progress,
    )  # fmt: skip
    written = evaluate.write_report(rows, args.out, size=size, pairs_per_sequence=args.pairs_per_sequence)
    print((Path(args.out) / "table3.md").read_text(), end="")
    pairs = len({(r["sequence"], r["pair"]) for r in rows})
    print(
        f"evaluated {len(methods)} methods on {pairs} pairs at {size[0]}x{size[1]}; "
        f"wrote {', '.join(written)} to {args.out}"
    )
    return 0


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
    size = _parse_size(args.size)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    stats = export.export(
        out, sequences, formats=formats, size=size, shard=shard, resume=args.resume,
        supersample=args.supersample, device=args.device, progress=not args.no_progress,
    )  # fmt: skip
    print(
        f"exported {stats['pairs']} pairs of {len(sequences)} sequences at {size[0]}x{size[1]} "
        f"(shard {shard[0]}/{shard[1]}): rendered {stats['rendered']} pairs, wrote {stats['written']} files, "
        f"skipped {stats['skipped']} existing; manifest {stats['manifest']}"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="torchflow", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser(
        "demo",
        help="render the demo driving view (depth, object ids) and complex-S4T4 pair 0 (frames, flow, NRMSE)",
    )
    demo.add_argument("--out", default="out/demo", help="output folder (created)")
    demo.add_argument("--width", type=int, default=640)
    demo.add_argument("--height", type=int, default=480)
    demo.add_argument("--device", default="cpu")
    demo.set_defaults(func=cmd_demo)

    bench = sub.add_parser("bench", help="benchmarks")
    bench.add_argument("what", choices=["raster", "flow", "silhouettes", "images", "accuracy", "dataset"])
    bench.add_argument(
        "--cases",
        default=None,
        help="raster: subset of 3.4k,84k,970k; flow, silhouettes: paper sequences (S1T1,complex-S4T4)",
    )
    bench.add_argument("--repeats", type=int, default=20)
    bench.add_argument("--supersample", default="1,2,4", help="images: supersampling factors")
    bench.add_argument("--blur", default="0,0.8", help="images: Gaussian blur sigmas in pixels")
    bench.add_argument(
        "--all-pairs", action="store_true", help="images: mean NRMSE over every pair of each sequence"
    )
    bench.add_argument("--out", default="out/accuracy", help="accuracy: folder for the report")
    bench.add_argument("--quick", action="store_true", help="accuracy: leave out 1280x960")
    bench.add_argument("--device", default="cpu")
    bench.add_argument("--no-open3d", action="store_true", help="skip the Open3D peer even if installed")
    bench.set_defaults(func=cmd_bench)

    info = sub.add_parser("info", help="version, device, threads, optional extras")
    info.set_defaults(func=cmd_info)

    validate = sub.add_parser(
        "validate",
        help="back-warp IMAGE2 onto IMAGE1 with FLOW; report the NRMSE where the warp exists",
    )
    validate.add_argument("image1", metavar="IMAGE1", help="frame t, PNG (8- or 16-bit grey, RGB or RGBA)")
    validate.add_argument("image2", metavar="IMAGE2", help="frame t + 1, PNG like IMAGE1")
    validate.add_argument(
        "flow",
        metavar="FLOW",
        help="forward flow t -> t + 1: Middlebury .flo, KITTI flow .png or .exr (u, v)",
    )
    validate.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="folder (created) for warped.png, error.png, flow_color.png and metrics.json",
    )
    validate.set_defaults(func=cmd_validate)

    evaluate = sub.add_parser(
        "evaluate",
        help="run flow methods on the paper's sequences: Table 3 (AAE, EPE), metrics per sequence, run time",
    )
    evaluate.add_argument(
        "--methods",
        default="tvl1,dis,farneback,horn-schunck",
        help="comma-separated: registered names (torchflow.methods), package.module:function or "
        "path/to/file.py:function",
    )
    evaluate.add_argument("--preset", default="paper", choices=["paper"], help="the sequences to choose from")
    evaluate.add_argument(
        "--sequences", default=None, help="comma-separated subset, e.g. S1T1,complex-S4T4 (default: all 32)"
    )
    evaluate.add_argument(
        "--pairs-per-sequence", type=int, default=1, metavar="N", help="the first N pairs of each sequence"
    )
    evaluate.add_argument("--limit", type=int, default=None, metavar="N", help="at most N pairs in all")
    evaluate.add_argument("--size", default="640x480", metavar="WxH", help="frame width x height in pixels")
    evaluate.add_argument(
        "--boundary-radius", type=int, default=3, metavar="R", help="occlusion-boundary region radius in px"
    )
    evaluate.add_argument("--out", default="out/evaluate", metavar="DIR", help="output folder (created)")
    evaluate.add_argument("--device", default="cpu")
    evaluate.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    evaluate.set_defaults(func=cmd_evaluate)

    export = sub.add_parser(
        "export",
        help="render paper sequences to a Sintel-style folder: images, flow, depth, masks, ids, cameras",
    )
    export.add_argument("--preset", default="paper", choices=["paper"], help="the sequences to choose from")
    export.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    export.add_argument(
        "--sequences", default=None, help="comma-separated subset, e.g. S1T1,complex-S4T4 (default: all 32)"
    )
    export.add_argument(
        "--formats",
        default="png,flo,kitti,exr",
        help="flow formats: png (colour wheel, flow_viz/), flo (flow/), kitti (flow_kitti/), exr (flow_exr/)",
    )
    export.add_argument("--size", default="640x480", metavar="WxH", help="frame width x height in pixels")
    export.add_argument(
        "--shard", default="0/1", metavar="I/N", help="export only the pairs whose global index %% N == I"
    )
    export.add_argument("--resume", action="store_true", help="skip files that already exist (complete)")
    export.add_argument("--supersample", type=int, default=2, choices=[1, 2, 4], help="image supersampling")
    export.add_argument("--device", default="cpu")
    export.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    export.set_defaults(func=cmd_export)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    device = getattr(args, "device", "cpu")
    try:
        if device.startswith("cuda") and not torch.cuda.is_available():
            raise UserError(f"--device {device} requested but CUDA is not available")
        for name in ("width", "height", "repeats"):
            if getattr(args, name, 1) < 1:
                raise UserError(f"--{name} must be >= 1")
        return args.func(args)
    except (UserError, ValueError, FileNotFoundError) as error:
        print(f"torchflow {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
