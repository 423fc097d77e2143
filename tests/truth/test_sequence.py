"""render_sequence: every frame rendered once, each pair bit-identical to render_pair."""

from __future__ import annotations

import threading

import pytest
import torch

import torchflow.view as view_module
from torchflow.scene.presets import paper_sequence
from torchflow.truth import OUTPUTS, render_pair, render_sequence

ALL = tuple(sorted(OUTPUTS))


def same(a, b) -> bool:
    if isinstance(a, dict):  # the objects' metadata
        return a.keys() == b.keys() and all(same(a[key], b[key]) for key in a)
    if isinstance(a, list):
        return a == b
    if a.is_floating_point():
        return torch.equal(torch.nan_to_num(a, nan=-7.0), torch.nan_to_num(b, nan=-7.0))
    return torch.equal(a, b)


class TestRenderSequence:
    @pytest.mark.parametrize("prefetch", [False, True])
    @pytest.mark.parametrize(("name", "supersample"), [("complex-S4T2", 1), ("S4T1", 2)])
    def test_pairs_equal_render_pair_bit_for_bit(self, name, supersample, prefetch):
        scene = paper_sequence(name, size=(36, 48), baseline=0.54)  # every output, stereo ones too
        frames = [0, 1, 2, 5]
        got = dict(render_sequence(scene, frames, outputs=ALL, supersample=supersample, prefetch=prefetch))
        assert list(got) == frames
        for frame in frames:
            expected = render_pair(scene, frame, outputs=ALL, supersample=supersample)
            assert set(got[frame]) == set(expected)
            for key in expected:
                assert same(got[frame][key], expected[key]), (frame, key)

    @pytest.mark.parametrize("prefetch", [False, True])
    def test_each_frame_is_rasterised_once(self, monkeypatch, prefetch):
        calls = []
        real = view_module.rasterize
        monkeypatch.setattr(view_module, "rasterize", lambda *a, **k: calls.append(1) or real(*a, **k))
        scene = paper_sequence("S4T1", size=(24, 32))
        outputs = ("flow", "valid", "flow_backward", "image1", "image2")
        pairs = list(render_sequence(scene, outputs=outputs, supersample=1, prefetch=prefetch))
        assert len(pairs) == scene.num_frames - 1 and len(calls) == scene.num_frames
        calls.clear()
        for frame in range(scene.num_frames - 1):
            render_pair(scene, frame, outputs=outputs, supersample=1)
        assert len(calls) == 2 * (scene.num_frames - 1)

    @pytest.mark.parametrize("prefetch", [False, True])
    def test_each_right_frame_is_rasterised_once(self, monkeypatch, prefetch):
        calls = []
        real = view_module.rasterize
        monkeypatch.setattr(view_module, "rasterize", lambda *a, **k: calls.append(1) or real(*a, **k))
        scene = paper_sequence("S4T1", size=(24, 32), baseline=0.54)
        outputs = ("flow", "valid", "disparity_valid", "image1", "image2", "image_right1", "image_right2")
        pairs = list(render_sequence(scene, outputs=outputs, supersample=1, prefetch=prefetch))
        assert len(pairs) == scene.num_frames - 1 and len(calls) == 2 * scene.num_frames

    @pytest.mark.parametrize("prefetch", [False, True])
    def test_changing_an_output_in_place_changes_no_other_pair(self, prefetch):
        scene = paper_sequence("S4T1", size=(24, 32))
        outputs = ("flow", "depth", "image1", "image2", "depth_next")
        expected = render_pair(scene, 1, outputs=outputs, supersample=1)
        for frame, pair in render_sequence(scene, [0, 1], outputs=outputs, supersample=1, prefetch=prefetch):
            if frame == 0:
                pair["image2"].zero_()
                pair["depth"].zero_()
                pair["depth_next"].zero_()  # frame 1's depth: the next pair's "depth"
            else:
                assert all(same(pair[key], expected[key]) for key in outputs)

    def test_prefetch_with_shadows_motion_blur_and_steps(self):
        outputs = ("flow", "valid", "image1", "image2", "image1_linear")
        for strengths, step, frames in (({"shadows": 1.0}, 1, [0, 1, 2]), ({"blur": 0.5}, 2, [3, 0, 1])):
            scene = paper_sequence("S4T1", size=(30, 40), **strengths)
            got = dict(render_sequence(scene, frames, step=step, outputs=outputs, prefetch=True))
            for frame in frames:
                expected = render_pair(scene, frame, step=step, outputs=outputs)
                assert all(same(got[frame][key], expected[key]) for key in expected), (strengths, frame)

    def test_prefetch_thread_ends_with_the_sequence(self):
        def image_threads():
            return [t for t in threading.enumerate() if t.name.startswith("torchflow-images")]

        scene = paper_sequence("S4T1", size=(24, 32))
        pairs = render_sequence(scene, outputs=("image1", "image2"), supersample=1, prefetch=True)
        next(pairs)
        assert image_threads()
        pairs.close()  # left after the first pair: the images started for the next are dropped
        assert not image_threads()
        list(render_sequence(scene, [0, 1], outputs=("image1",), supersample=1, prefetch=True))
        assert not image_threads()

    def test_prefetch_raises_the_images_error_and_leaves_no_thread(self):
        scene = paper_sequence("S4T1", size=(24, 32))
        for prefetch in (False, True):
            with pytest.raises(ValueError, match="no MipTexture for material 0"):
                list(render_sequence(scene, outputs=("flow", "image1"), textures={}, prefetch=prefetch))
        assert not [t for t in threading.enumerate() if t.name.startswith("torchflow-images")]

    @pytest.mark.parametrize("frames", [[0, 1, 9], [0, None, 1], [0, 2, "x"], [0, 1.0], [0, -1]])
    def test_prefetch_yields_and_refuses_frames_as_without(self, frames):
        scene = paper_sequence("S4T1", size=(24, 32))  # 10 frames: pairs 0 .. 8
        outcomes = []
        for prefetch in (False, True):
            got = []
            with pytest.raises(ValueError) as error:
                for frame, _ in render_sequence(scene, frames, outputs=("flow", "image2"), prefetch=prefetch):
                    got.append(frame)
            outcomes.append((got, str(error.value)))
        assert outcomes[0] == outcomes[1]

    def test_prefetch_rasterises_only_what_is_read(self, monkeypatch):
        calls = []
        real = view_module.rasterize
        monkeypatch.setattr(
            view_module, "rasterize", lambda *a, **k: calls.append(a[2].width) or real(*a, **k)
        )
        scene = paper_sequence("S4T1", size=(24, 32))
        outputs = ("objects", "image1", "image2")  # no output reads a 1× raster: one 2× raster a frame
        list(render_sequence(scene, outputs=outputs, supersample=2, supersample_mode="full", prefetch=True))
        assert calls == [64] * scene.num_frames

    def test_bad_options_and_frames(self):
        scene = paper_sequence("S4T1", size=(24, 32))
        with pytest.raises(TypeError, match="supersampel"):
            next(render_sequence(scene, supersampel=2))
        with pytest.raises(ValueError, match="frame must be"):
            list(render_sequence(scene, [scene.num_frames - 1]))
