"""Sizes of the paper's presets and the demo street: (H, W) in, (H, W) out; the former keywords warn."""

from __future__ import annotations

import warnings

import pytest

from torchflow.arguments import PAPER_SIZE
from torchflow.scene.demo_street import demo_scene
from torchflow.scene.presets import paper_intrinsics, paper_sequence


class TestSize:
    def test_size_is_height_then_width(self):
        scene = paper_sequence("S1T1", size=(30, 40))
        assert scene.intrinsics.size == (30, 40) and (scene.intrinsics.height, scene.intrinsics.width) == (
            30,
            40,
        )
        assert paper_intrinsics((30, 40)) == scene.intrinsics == paper_intrinsics(size=(30, 40))

    def test_default_is_the_papers(self):
        assert PAPER_SIZE == (480, 640)
        assert paper_intrinsics().size == PAPER_SIZE and paper_sequence("S4T4").intrinsics.size == PAPER_SIZE
        assert paper_intrinsics().fx == pytest.approx(35.0 / 36.0 * 640, rel=1e-15)

    def test_the_demo_street_keeps_its_size_unflipped(self):
        assert demo_scene(size=(30, 40)).intrinsics == paper_intrinsics((30, 40))
        assert demo_scene(size=(40, 30)).intrinsics.size == (40, 30)

    @pytest.mark.parametrize("size", [(0, 40), (30,), (30, 40.0), "30x40", 30])
    def test_bad_size_names_it(self, size):
        for make in (lambda: paper_sequence("S1T1", size=size), lambda: paper_intrinsics(size),
                     lambda: demo_scene(size=size)):  # fmt: skip
            with pytest.raises(ValueError, match="size"):
                make()

    def test_new_keywords_do_not_warn(self):
        with warnings.catch_warnings():
            warnings.simplefilter("error", DeprecationWarning)
            paper_sequence("S1T1", size=(30, 40))
            paper_intrinsics((30, 40))


class TestDeprecatedWidthHeight:
    def test_paper_sequence(self):
        with pytest.deprecated_call(match=r"paper_sequence\(width=..., height=...\) is deprecated"):
            old = paper_sequence("S1T1", width=40, height=30)
        assert old.intrinsics == paper_sequence("S1T1", size=(30, 40)).intrinsics
        with pytest.deprecated_call():  # one left out takes the paper's
            assert paper_sequence("S1T1", width=320).intrinsics.size == (480, 320)
        with pytest.raises(ValueError, match="not size and the deprecated"):
            paper_sequence("S1T1", size=(30, 40), height=30)

    def test_paper_intrinsics(self):
        with pytest.deprecated_call(match=r"paper_intrinsics\(width=..., height=...\)") as record:
            old = paper_intrinsics(width=40, height=30)
        assert old == paper_intrinsics((30, 40)) and record[0].filename == __file__
        with pytest.deprecated_call():
            assert paper_intrinsics(height=240).size == (240, 640)
        with pytest.deprecated_call(), pytest.raises(ValueError, match="height, width"):
            paper_intrinsics(width=0, height=30)
