"""The one mechanism that names the flag in a library rule's message (`flag_message`, `FlagNames`), the
deprecated --blur, and the flags that other flags make required."""

from __future__ import annotations

import argparse

import pytest

from torchflow.errors import UserError
from torchflow.tools import bench
from torchflow.tools.cli import build_parser, main
from torchflow.tools.cli_args import FlagNames, command, flag_message


def parser_of(argv: list[str]) -> argparse.Namespace:
    return build_parser().parse_args(argv)


class TestFlagMessage:
    FLAGS = {"size": "--size", "pairs_per_sequence": "--pairs-per-sequence", "radius": "--boundary-radius"}

    def test_the_argument_named_first(self):
        assert flag_message("size must be (H, W), got (0, 4)", self.FLAGS) == (
            "--size: size must be (H, W), got (0, 4)"
        )
        message = "pairs_per_sequence must be an int >= 1 (not the size), got 0"
        assert flag_message(message, self.FLAGS) == f"--pairs-per-sequence: {message}"

    def test_a_library_name_that_is_not_the_flags(self):
        assert flag_message("radius must be >= 0", self.FLAGS) == "--boundary-radius: radius must be >= 0"

    def test_whole_words_only(self):
        for message in (
            "sizes differ",
            "the image_size is odd",
            "a resize failed",
            "--size 64by48: expected",
        ):
            assert flag_message(message, self.FLAGS) == message

    def test_a_message_naming_the_flag_is_left_alone(self):
        message = "unknown --pairs-per-sequence 3; the size is fixed"
        assert flag_message(message, self.FLAGS) == message

    def test_a_message_naming_no_argument_is_left_alone(self):
        assert flag_message("unknown method 'nope'", self.FLAGS) == "unknown method 'nope'"

    def test_every_option_and_positional_of_a_command(self):
        parser = argparse.ArgumentParser()
        sub = parser.add_subparsers()
        child = command(sub, "job", "a job", lambda args: 0, arguments={"flow_methods": "--methods"})
        child.add_argument("image1", metavar="IMAGE1")
        child.add_argument("--pairs-per-sequence", type=int)
        child.add_argument("--methods")
        flags = parser.parse_args(["job", "x.png"]).flags.mapping()
        assert flags == {
            "image1": "IMAGE1",
            "pairs_per_sequence": "--pairs-per-sequence",
            "methods": "--methods",
            "flow_methods": "--methods",
        }

    def test_every_command_has_its_mapping(self):
        for argv in (["demo"], ["info"], ["export", "--out", "x"], ["evaluate"], ["bench", "images"]):
            assert isinstance(parser_of(argv).flags, FlagNames)
        assert parser_of(["evaluate"]).flags.mapping()["radius"] == "--boundary-radius"
        assert parser_of(["bench", "images"]).flags.mapping()["filter_sigmas"] == "--filter-sigma"

    def test_main_maps_a_library_error(self, monkeypatch, capsys):
        def library(methods, sequences=None, *, pairs_per_sequence=2, **kwargs):
            raise UserError("pairs_per_sequence must be an int >= 1, got 0")

        from torchflow.evaluation import evaluate

        monkeypatch.setattr(evaluate, "evaluate", library)
        assert main(["evaluate", "--methods", "horn-schunck", "--out", "/tmp/unused-by-the-test"]) == 2
        err = capsys.readouterr().err
        assert err == (
            "torchflow evaluate: error: --pairs-per-sequence: pairs_per_sequence must be an int >= 1, got 0\n"
        )


class TestEmptyLists:
    @pytest.mark.parametrize(
        ("argv", "message"),
        [
            (["export", "--outputs", ""], "torchflow export: error: --outputs: outputs is empty; choose"),
            (
                ["export", "--outputs", "disparty"],
                "--outputs: outputs has unknown names ['disparty'] (did you",
            ),
            (["export", "--sequences", ","], "torchflow export: error: --sequences: sequences is empty"),
            (["export", "--formats", ""], "torchflow export: error: --formats: formats is empty"),
        ],
    )
    def test_export(self, tmp_path, capsys, argv, message):
        assert main([*argv, "--size", "32x24", "--out", str(tmp_path / "x"), "--no-progress"]) == 2
        assert message in capsys.readouterr().err
        assert not (tmp_path / "x").exists()


class TestFilterSigma:
    def test_new_flag(self):
        assert parser_of(["bench", "images", "--filter-sigma", "0.5"]).filter_sigma == "0.5"

    def test_old_flag_still_works_and_warns(self, capsys):
        assert parser_of(["bench", "images", "--blur", "0.5"]).filter_sigma == "0.5"
        assert capsys.readouterr().err == (
            "torchflow bench images: warning: --blur is deprecated and goes in the next release; use "
            "--filter-sigma\n"
        )

    def test_the_sigmas_reach_the_benchmark(self, monkeypatch, capsys):
        calls = []
        monkeypatch.setattr(bench, "bench_images", lambda *args, **kwargs: calls.append(args))
        assert main(["bench", "images", "--blur", "0,1.5"]) == 0
        assert calls[0][2] == [0.0, 1.5]
        assert "--blur is deprecated" in capsys.readouterr().err


class TestRequiredFlags:
    """Every missing required flag is named: argparse's own and those other flags make required."""

    @pytest.mark.parametrize(
        ("argv", "named"),
        [
            (["export"], "--out"),
            (["validate", "a.png"], "IMAGE2, FLOW"),
            (["bench"], "BENCHMARK"),
            ([], "COMMAND"),
        ],
    )
    def test_argparse(self, capsys, argv, named):
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2
        assert f"the following arguments are required: {named}" in capsys.readouterr().err

    def test_random_export_needs_count(self, tmp_path, capsys):
        assert main(["export", "--preset", "random", "--out", str(tmp_path / "x")]) == 2
        assert capsys.readouterr().err == (
            "torchflow export: error: --preset random needs --count N, the number of pairs\n"
        )
        assert not (tmp_path / "x").exists()
