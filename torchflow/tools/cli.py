"""The `torchflow` command: demo, bench, info, validate, evaluate, export.

Exit status: 0 when the job is done; 1 when it fails (the traceback is printed); 2 for a mistake in what
was asked (one line `torchflow COMMAND: error: ...` on stderr, raised as `torchflow.errors.UserError`);
130 when interrupted (Ctrl-C). docs/cli.md describes every command.
"""

from __future__ import annotations

import argparse
import sys

import torch

from torchflow.errors import UserError
from torchflow.tools.cli_args import (
    HelpFormatter,
    _add_device,
    _add_size,
    _check_counts,
    _command,
    check_out,
    parse_device,
    parse_size,
)
from torchflow.tools.cli_bench import _add_bench
from torchflow.tools.cli_jobs import _add_evaluate, _add_export, _add_validate


def cmd_demo(args) -> int:
    from torchflow.tools.demo import write_demo

    write_demo(args.out, size=args.size, device=args.device)
    return 0


def cmd_info(args) -> int:
    import importlib.util

    import torchflow

    extras = {name: importlib.util.find_spec(name) is not None for name in ("open3d", "cv2", "matplotlib")}
    print(f"torchflow {torchflow.__version__}, torch {torch.__version__}")
    print(f"cuda available: {torch.cuda.is_available()}; torch threads: {torch.get_num_threads()}")
    print("optional extras: " + ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in extras.items()))
    return 0


def _add_demo(sub) -> None:
    demo = _command(
        sub, "demo",
        "render the demo driving view (depth, object ids) and complex-S4T4 pair 0 (frames, flow, NRMSE)",
        cmd_demo,
    )  # fmt: skip
    demo.add_argument("--out", default="out/demo", metavar="DIR", help="output folder (created)")
    _add_size(demo)
    _add_device(demo)


def _add_info(sub) -> None:
    _command(sub, "info", "print the version, CUDA availability, torch threads and optional extras", cmd_info)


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
