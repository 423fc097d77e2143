"""The README and the docs pages written as guides run as written: every ```python block succeeds and prints
what its comments say, every relative link of the README points at a file of the repository, the README
stays short, and each picture made by a script in docs/images/ is what its script makes today."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = (README, ROOT / "docs" / "stereo.md", ROOT / "docs" / "factors.md")
FIGURES = ROOT / "docs" / "images"
MAX_LINES = 179

_BLOCK = re.compile(r"^```python\n(.*?)^```", re.MULTILINE | re.DOTALL)
_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
_EXPECTED = re.compile(r"^print\(.*\)  # (.*)$")

# Runs every block in one fresh interpreter (imports and texture building are paid once), each block in
# its own namespace as __main__ and its own empty working folder, so no block can lean on another's
# names or files. Reports, per block, its stdout or the traceback.
_RUNNER = textwrap.dedent(
    """
    import contextlib, io, json, os, sys, traceback
    blocks, folder = json.loads(sys.stdin.read()), sys.argv[1]
    results = []
    for k, code in enumerate(blocks):
        os.chdir(os.path.join(folder, f"block{k}"))
        out = io.StringIO()
        try:
            with contextlib.redirect_stdout(out):
                exec(compile(code, f"README block {k + 1}", "exec"), {"__name__": "__main__"})
            results.append({"ok": True, "stdout": out.getvalue()})
        except BaseException:
            results.append({"ok": False, "stdout": out.getvalue(), "error": traceback.format_exc()})
    print(json.dumps(results))
    """
)


def python_blocks(page: Path = README) -> list[str]:
    return _BLOCK.findall(page.read_text(encoding="utf-8"))


def all_blocks() -> list[tuple[str, int, str]]:
    """(page name, index on the page, code) of every block of `PAGES`."""
    return [(page.name, k, block) for page in PAGES for k, block in enumerate(python_blocks(page))]


def expected_output(block: str) -> list[str]:
    """The lines a block must print: the comment after every top-level `print(...)` line."""
    return [m.group(1) for line in block.splitlines() if (m := _EXPECTED.match(line))]


@pytest.fixture(scope="module")
def block_results(tmp_path_factory) -> list[dict]:
    blocks = [block for _, _, block in all_blocks()]
    folder = tmp_path_factory.mktemp("readme")
    for k in range(len(blocks)):
        (folder / f"block{k}").mkdir()
    proc = subprocess.run(
        [sys.executable, "-c", _RUNNER, str(folder)],
        input=json.dumps(blocks),
        capture_output=True,
        text=True,
        cwd=folder,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


class TestReadme:
    def test_has_python_blocks_that_say_what_they_print(self):
        assert len(python_blocks()) >= 5
        for page in PAGES:
            assert python_blocks(page), page.name
        for _, _, block in all_blocks():
            prints = [line for line in block.splitlines() if line.startswith("print(")]
            assert prints and len(expected_output(block)) == len(prints), block

    @pytest.mark.parametrize("index", range(len(all_blocks())), ids=[f"{p}-{k}" for p, k, _ in all_blocks()])
    def test_block_runs_and_prints_what_it_says(self, block_results, index):
        result = block_results[index]
        assert result["ok"], result.get("error")
        block = all_blocks()[index][2]
        assert result["stdout"].splitlines() == expected_output(block)

    def test_relative_links_point_at_files(self):
        text = README.read_text(encoding="utf-8")
        links = [link for link in _LINK.findall(text) if not re.match(r"^[a-z]+:", link)]
        assert links
        missing = [link for link in links if not (ROOT / link.split("#")[0]).exists()]
        assert not missing, f"README links to missing files: {missing}"

    def test_is_shorter_than_180_lines(self):
        lines = README.read_text(encoding="utf-8").splitlines()
        assert len(lines) <= MAX_LINES, f"README.md has {len(lines)} lines (at most {MAX_LINES})"


def _figure_script(name: str):
    spec = importlib.util.spec_from_file_location(f"figure_{name}", FIGURES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class TestFigures:
    """The committed pictures are what their printed commands make now (pixels, not the PNG bytes, which
    depend on the zlib that encodes them)."""

    @pytest.mark.parametrize(
        ("name", "make"),
        [
            ("overview", lambda m: m.overview()),
            ("stereo", lambda m: m.stereo_picture()[0]),
            ("factors", lambda m: m.factors_picture()),
            ("environment", lambda m: m.environment_picture()),
            ("crossing", lambda m: m.crossing_picture()),
        ],
    )
    def test_committed_picture_is_what_its_script_makes(self, name, make):
        from PIL import Image

        made = np.asarray(make(_figure_script(name)))
        committed = np.asarray(Image.open(FIGURES / f"{name}.png").convert("RGB"))
        assert made.shape == committed.shape
        assert np.array_equal(made, committed), (
            f"docs/images/{name}.png is stale: python3 docs/images/{name}.py"
        )

    @pytest.mark.parametrize(
        "name", ["overview", "stereo", "factors", "environment", "textured", "tracks", "crossing"]
    )
    def test_script_is_printed_beside_its_picture(self, name):
        command = f"python3 docs/images/{name}.py --out docs/images/{name}.png"
        pages = [README, *(ROOT / "docs").glob("*.md")]
        shown = [page for page in pages if f"images/{name}.png)" in page.read_text(encoding="utf-8")]
        assert shown, name
        for page in shown:
            assert command in page.read_text(encoding="utf-8"), page.name
