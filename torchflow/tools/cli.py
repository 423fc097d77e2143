"""The `torchflow` command: demo, bench, info, validate, evaluate, export, preview, sheet.

Exit status: 0 when the job is done; 1 when it fails (the traceback is printed); 2 for a mistake in what
was asked (one line `torchflow COMMAND: error: ...` on stderr, raised as `torchflow.errors.UserError`,
with the flag in front where the library's message names the argument the flag sets: `flag_message`);
130 when interrupted (Ctrl-C). docs/cli.md describes every command.
"""

from __future__ import annotations

import argparse
import sys

import torch

from torchflow.errors import UserError
from torchflow.tools.cli_args import (
    HelpFormatter,
    add_device,
    add_size,
    check_counts,
    check_out,
    command,
    flag_message,
    parse_device,
    parse_size,
)
from torchflow.tools.cli_bench import add_bench
from torchflow.tools.cli_evaluate import add_evaluate
from torchflow.tools.cli_export import add_export
from torchflow.tools.cli_preview import add_preview, add_sheet
from torchflow.tools.cli_validate import add_validate

__all__ = ["add_demo", "add_info", "build_parser", "check_arguments", "cmd_demo", "cmd_info", "main"]


def cmd_demo(args) -> int:
    """`torchflow demo`: `torchflow.tools.demo.write_demo`."""
    from torchflow.tools.demo import write_demo

    write_demo(args.out, size=args.size, device=args.device)
    return 0


def cmd_info(args) -> int:
    """`torchflow info`: the versions, CUDA, torch threads and the optional extras found."""
    import importlib.util

    import torchflow

    found = ("open3d", "cv2", "matplotlib", "imageio_ffmpeg")
    extras = {name: importlib.util.find_spec(name) is not None for name in found}
    print(f"torchflow {torchflow.__version__}, torch {torch.__version__}")
    print(f"cuda available: {torch.cuda.is_available()}; torch threads: {torch.get_num_threads()}")
    print("optional extras: " + ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in extras.items()))
    return 0


def add_demo(sub) -> None:
    """The `demo` subcommand."""
    from torchflow.tools.demo import DEMO_FILES

    demo = command(
        sub, "demo",
        "render the demo street (depth, materials) and complex-S4T4 pair 0 (frames, flow, mask, NRMSE) with "
        "its frame 0 seen by a stereo rig (right image, disparity, classes)",
        cmd_demo,
    )  # fmt: skip
    demo.add_argument(
        "--out", default="out/demo", metavar="DIR",
        help=f"output folder (created) for {', '.join(DEMO_FILES)} (docs/cli.md gives their units and "
        "colours)",
    )  # fmt: skip
    add_size(demo)
    add_device(demo)


def add_info(sub) -> None:
    """The `info` subcommand."""
    command(sub, "info", "print the version, CUDA availability, torch threads and optional extras", cmd_info)


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command and flag."""
    parser = argparse.ArgumentParser(
        prog="torchflow",
        description="Synthetic driving sequences with exact ground-truth optical flow.",
        epilog="exit status: 0 done, 1 the job failed (traceback), 2 a mistake in the command (one line), "
        "130 interrupted. Each command has its own --help; docs/cli.md describes them all.",
        formatter_class=HelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (add_demo, add_bench, add_info, add_validate, add_evaluate, add_export, add_preview,
                add_sheet):  # fmt: skip
        add(sub)
    return parser


def check_arguments(args) -> None:
    """Turn --size, --device and --out into what the commands take, or raise a UserError (the text's own
    naming the flag, the library rules' naming the argument)."""
    if getattr(args, "size", None) is not None:
        args.size = parse_size(args.size)
    if hasattr(args, "device"):
        args.device = parse_device(args.device)
    if getattr(args, "out", None) is not None:
        args.out = check_out(args.out)
    check_counts(args)


def main(argv: list[str] | None = None) -> int:
    """Run the command line `argv` (default sys.argv[1:]); returns the exit status (module docstring)."""
    args = build_parser().parse_args(argv)
    try:
        check_arguments(args)
        return args.func(args)
    except UserError as error:
        message = flag_message(" ".join(str(error).splitlines()), args.flags.mapping())
        print(f"{args.prog}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{args.prog}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
