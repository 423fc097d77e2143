"""The README runs as written: every ```python block succeeds and prints what its comments say, every
relative link points at a file of the repository, and the page stays short."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MAX_LINES = 150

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


def python_blocks() -> list[str]:
    return _BLOCK.findall(README.read_text(encoding="utf-8"))


def expected_output(block: str) -> list[str]:
    """The lines a block must print: the comment after every top-level `print(...)` line."""
    return [m.group(1) for line in block.splitlines() if (m := _EXPECTED.match(line))]


@pytest.fixture(scope="module")
def block_results(tmp_path_factory) -> list[dict]:
    blocks = python_blocks()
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
        blocks = python_blocks()
        assert len(blocks) >= 5
        for block in blocks:
            prints = [line for line in block.splitlines() if line.startswith("print(")]
            assert prints and len(expected_output(block)) == len(prints), block

    @pytest.mark.parametrize("index", range(len(python_blocks())))
    def test_block_runs_and_prints_what_it_says(self, block_results, index):
        result = block_results[index]
        assert result["ok"], result.get("error")
        block = python_blocks()[index]
        assert result["stdout"].splitlines() == expected_output(block)

    def test_relative_links_point_at_files(self):
        text = README.read_text(encoding="utf-8")
        links = [link for link in _LINK.findall(text) if not re.match(r"^[a-z]+:", link)]
        assert links
        missing = [link for link in links if not (ROOT / link.split("#")[0]).exists()]
        assert not missing, f"README links to missing files: {missing}"

    def test_is_at_most_150_lines(self):
        lines = README.read_text(encoding="utf-8").splitlines()
        assert len(lines) <= MAX_LINES, f"README.md has {len(lines)} lines (at most {MAX_LINES})"
