"""The demo: the KITTI disparity colours, the files it writes (those docs/cli.md lists), and the sizes it
refuses before any work."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from torchflow import arguments
from torchflow.errors import UserError
from torchflow.scene.classes import CLASS_COLOURS, SemanticClass
from torchflow.tools import demo
from torchflow.tools.cli import main

CLI_DOC = Path(__file__).resolve().parents[2] / "docs" / "cli.md"


def documented_demo_files() -> list[str]:
    """The file names the `--out DIR` item of docs/cli.md's demo section lists, in order."""
    section = CLI_DOC.read_text().split("## `torchflow demo`")[1].split("\n## ")[0]
    item = section.split("- `--out DIR`")[1].split("\n- ")[0]
    return re.findall(r"`([\w.]+\.png)`", item)


def test_the_docs_list_the_files_the_demo_writes(tmp_path, capsys):
    assert main(["demo", "--size", "32x24", "--out", str(tmp_path / "demo")]) == 0
    written = sorted(path.name for path in (tmp_path / "demo").iterdir())
    assert written == sorted(demo.DEMO_FILES)
    assert documented_demo_files() == list(demo.DEMO_FILES)
    output = capsys.readouterr().out
    assert all(name in output for name in demo.DEMO_FILES)  # each part's line names its files


def test_depth_in_centimetres(tmp_path):
    depth = np.array([[1.0, 2.344, np.inf, 700.0]])
    assert demo._depth_cm(depth).tolist() == [[100, 234, 0, 65535]]


class TestSizeRefusedAtOnce:
    @pytest.fixture(autouse=True)
    def eight_gib(self, monkeypatch):
        monkeypatch.setattr(arguments, "available_memory", lambda: 8 * 2**30)

    def test_library(self, tmp_path):
        with pytest.raises(UserError, match=r"^size 20000x20000 \(H x W\) needs about 95.4 GiB .* 8.0 GiB"):
            demo.write_demo(tmp_path / "demo", size=(20000, 20000))
        assert not (tmp_path / "demo").exists()

    @pytest.mark.parametrize("command", ["demo", "evaluate"])
    def test_command(self, tmp_path, capsys, command):
        assert main([command, "--size", "20000x20000", "--out", str(tmp_path / "out")]) == 2
        captured = capsys.readouterr()
        assert captured.out == "" and captured.err.count("\n") == 1
        assert captured.err.startswith(f"torchflow {command}: error: --size: size 20000x20000 (H x W) needs")
        assert "GiB of working memory, but 8.0 GiB is available" in captured.err
        assert not (tmp_path / "out").exists()


class TestDisparityColours:
    def test_black_at_zero_and_nan_white_at_the_top(self):
        values = np.array([[0.0, np.nan, 10.0, 20.0]])
        colours = demo.disparity_colours(values, max_disparity=20.0)
        assert colours.shape == (1, 4, 3) and colours.dtype == np.uint8
        assert colours[0, 0].tolist() == [0, 0, 0] and colours[0, 1].tolist() == [0, 0, 0]
        assert colours[0, 3].tolist() == [255, 255, 255]
        # the devkit's map is continuous: neighbouring disparities get neighbouring colours
        ramp = demo.disparity_colours(np.linspace(0, 1, 1001)[None], 1.0)[0].astype(int)
        assert int(np.abs(np.diff(ramp, axis=0)).max()) <= 6


def test_stereo_pictures(tmp_path):
    demo._demo_stereo(tmp_path, 64, 48, "cpu")
    for name in ("image_right1.png", "disparity.png", "class.png"):
        assert np.array(Image.open(tmp_path / name)).shape == (48, 64, 3)
    classes = {tuple(c) for c in np.array(Image.open(tmp_path / "class.png")).reshape(-1, 3).tolist()}
    assert classes <= {CLASS_COLOURS[c] for c in SemanticClass} and len(classes) >= 5
