"""Ctrl-C during `torchflow demo` and `torchflow export`: one line, exit status 130, and no temporary file
left beside the files already written (the writers are atomic)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from torchflow.tools.cli import main


def temporary_files(folder: Path) -> list[Path]:
    """Every file under `folder` that is not a finished output: hidden or named like a temporary file."""
    return [p for p in folder.rglob("*") if p.name.startswith(".") or "tmp" in p.name.lower()]


@pytest.fixture(params=["while writing", "before the rename"])
def interrupt_at(request, monkeypatch):
    """interrupt_at(n): the n-th file written is interrupted, halfway through its bytes or once they are all
    written but before its rename to the final name."""

    def arm(n: int) -> None:
        count = {"writes": 0, "renames": 0}
        if request.param == "while writing":
            real_write_bytes = Path.write_bytes

            def write_bytes(self, data):
                count["writes"] += 1
                if count["writes"] == n:
                    real_write_bytes(self, data[: len(data) // 2])
                    raise KeyboardInterrupt
                return real_write_bytes(self, data)

            monkeypatch.setattr(Path, "write_bytes", write_bytes)
        else:
            real_replace = os.replace

            def replace(source, target):
                count["renames"] += 1
                if count["renames"] == n:
                    raise KeyboardInterrupt
                return real_replace(source, target)

            monkeypatch.setattr(os, "replace", replace)

    return arm


def assert_interrupted(capsys, prog: str) -> None:
    captured = capsys.readouterr()
    assert captured.err.splitlines()[-1] == f"{prog}: interrupted"
    assert captured.err.count(f"{prog}: interrupted") == 1


def test_interrupted_demo_leaves_no_temporary_file(tmp_path, capsys, interrupt_at):
    out = tmp_path / "demo"
    interrupt_at(3)
    assert main(["demo", "--size", "64x48", "--out", str(out)]) == 130
    assert_interrupted(capsys, "torchflow demo")
    assert temporary_files(out) == []
    assert len(list(out.iterdir())) == 2  # the two files finished before the interrupt stay


def test_interrupted_export_leaves_no_temporary_file(tmp_path, capsys, interrupt_at):
    out = tmp_path / "export"
    interrupt_at(6)
    argv = ["export", "--out", str(out), "--sequences", "S4T1", "--formats", "flo", "--size", "32x24"]
    assert main([*argv, "--supersample", "1", "--no-progress"]) == 130
    assert_interrupted(capsys, "torchflow export")
    files = [p for p in out.rglob("*") if p.is_file()]
    assert len(files) >= 5 and temporary_files(out) == []
