"""What every `torchflow` command shares: --size, --device and --out checked once, name and number
lists, library defaults, and the help layout."""

from __future__ import annotations

import argparse
import inspect
import os
from pathlib import Path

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
    """A UserError for a count option below its least value (--repeats 0, --workers -1, --clip 1, ...)."""
    for name, least in (("repeats", 1), ("batch_size", 1), ("workers", 0), ("clip", 2)):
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
