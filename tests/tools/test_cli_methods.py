"""`--methods package.module:function` finds a module in the current folder, as `python -m` would."""

from __future__ import annotations

import sys

import pytest
import torch

from torchflow.errors import UserError
from torchflow.methods import get_method
from torchflow.tools.cli import main

MODULE = """
import torch

from torchflow.methods import Method


def zero(image1, image2):
    return torch.zeros(2, *image1.shape[1:])


needs_absent = Method("cwd-needs-absent", zero, requires=("torchflow_no_such_module",))
"""


@pytest.fixture
def project(tmp_path, monkeypatch):
    """tmp_path as the current folder, holding cwd_flows.py and the package cwd_pkg/flows.py."""
    (tmp_path / "cwd_flows.py").write_text(MODULE)
    (tmp_path / "cwd_pkg").mkdir()
    (tmp_path / "cwd_pkg" / "__init__.py").write_text("")
    (tmp_path / "cwd_pkg" / "flows.py").write_text(MODULE)
    monkeypatch.chdir(tmp_path)
    path = list(sys.path)
    yield tmp_path
    for name in ("cwd_flows", "cwd_pkg", "cwd_pkg.flows"):
        sys.modules.pop(name, None)
    assert sys.path == path  # the folder is on sys.path only while importing


class TestModuleInTheCurrentFolder:
    @pytest.mark.parametrize("name", ["cwd_flows:zero", "cwd_pkg.flows:zero"])
    def test_found(self, project, name):
        method = get_method(name)
        flow = method(torch.rand(3, 8, 12), torch.rand(3, 8, 12))
        assert method.name == name and torch.equal(flow, torch.zeros(2, 8, 12))
        assert sys.modules[name.partition(":")[0]].__file__.startswith(str(project))

    def test_not_found_elsewhere(self, project, tmp_path_factory, monkeypatch):
        monkeypatch.chdir(tmp_path_factory.mktemp("elsewhere"))
        with pytest.raises(UserError, match="method 'cwd_flows:zero': cannot import 'zero' from 'cwd_flows'"):
            get_method("cwd_flows:zero")

    def test_through_evaluate(self, project, capsys):
        """The module is imported (its Method's missing requirement is what stops the run)."""
        assert main(["evaluate", "--methods", "cwd_pkg.flows:needs_absent", "--out", "report"]) == 2
        err = capsys.readouterr().err
        assert err.startswith(
            "torchflow evaluate: error: method 'cwd-needs-absent' needs torchflow_no_such_module"
        )
        assert err.count("\n") == 1
        assert not (project / "report").exists()


def test_help_says_where_modules_are_found(capsys):
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    assert "current folder first, as python -m" in " ".join(capsys.readouterr().out.split())
