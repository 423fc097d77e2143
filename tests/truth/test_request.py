"""The options of a request (`PairOptions`: one place for the defaults) and its step and frame rules."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from torchflow import arguments
from torchflow.errors import UserError
from torchflow.render import DEFAULT_SUPERSAMPLE_MODE
from torchflow.scene.presets import paper_sequence
from torchflow.truth import PairOptions, render_pair, render_sequence
from torchflow.truth.request import check_pair_frame, check_pair_step

from .test_sequence import same

IMAGES = ("image1", "image2")


@pytest.fixture(scope="module")
def scene():
    return paper_sequence("S4T1", size=(24, 32))  # 10 frames


class TestPairOptions:
    def test_defaults_are_the_named_ones(self):
        options = PairOptions()
        assert (options.near, options.supersample) == (arguments.NEAR, arguments.DEFAULT_SUPERSAMPLE)
        assert (options.dtype, options.device, options.filter_sigma) == (torch.float32, None, None)
        assert options.supersample_mode == DEFAULT_SUPERSAMPLE_MODE

    def test_render_pair_defaults_are_the_options(self, scene):
        given = {field.name: getattr(PairOptions(), field.name) for field in dataclasses.fields(PairOptions)}
        plain = render_pair(scene, 0, outputs=IMAGES + ("flow", "mask"))
        explicit = render_pair(scene, 0, outputs=IMAGES + ("flow", "mask"), **given)
        assert all(same(plain[key], explicit[key]) for key in plain)

    @pytest.mark.parametrize(
        ("bad", "message"),
        [({"dtype": torch.float16}, "dtype must be"), ({"occlusion_tolerance": 1.0}, "occlusion_tolerance")],
    )
    def test_bad_values(self, scene, bad, message):
        with pytest.raises(UserError, match=message):
            PairOptions(**bad)
        with pytest.raises(UserError, match=message):
            render_pair(scene, 0, **bad)

    def test_unknown_option(self, scene):
        with pytest.raises(TypeError, match=r"render_pair got unknown options \['supersampel'\]"):
            render_pair(scene, 0, supersampel=2)
        with pytest.raises(TypeError, match=r"render_sequence got unknown options \['nearr'\]"):
            next(render_sequence(scene, nearr=0.1))


class TestFilterSigma:
    def test_filter_sigma_filters(self, scene):
        sharp = render_pair(scene, 0, outputs=IMAGES, supersample=1, filter_sigma=0.0)
        soft = render_pair(scene, 0, outputs=IMAGES, supersample=1, filter_sigma=2.0)
        default = render_pair(scene, 0, outputs=IMAGES, supersample=1)
        assert not torch.equal(sharp["image1"], soft["image1"])
        assert not torch.equal(sharp["image1"], default["image1"])

    def test_blur_sigma_is_its_old_name(self, scene):
        new = render_pair(scene, 0, outputs=IMAGES, supersample=1, filter_sigma=0.0)
        with pytest.warns(
            DeprecationWarning, match=r"blur_sigma=.*renamed render_pair\(filter_sigma="
        ) as seen:
            old = render_pair(scene, 0, outputs=IMAGES, supersample=1, blur_sigma=0.0)
        assert seen[0].filename == __file__  # the warning points at the caller
        assert all(torch.equal(new[key], old[key]) for key in IMAGES)

    def test_blur_sigma_in_a_sequence(self, scene):
        new = dict(render_sequence(scene, [0, 1], outputs=IMAGES, supersample=1, filter_sigma=0.5))
        with pytest.warns(DeprecationWarning, match="render_sequence"):
            old = dict(render_sequence(scene, [0, 1], outputs=IMAGES, supersample=1, blur_sigma=0.5))
        assert all(torch.equal(new[k][key], old[k][key]) for k in (0, 1) for key in IMAGES)

    def test_not_both(self, scene):
        with pytest.raises(UserError, match="not both filter_sigma and blur_sigma"):
            render_pair(scene, 0, outputs=IMAGES, filter_sigma=0.0, blur_sigma=0.0)


class TestStepAndFrame:
    def test_step_is_named(self, scene):
        assert check_pair_step(scene, 9) == 9
        with pytest.raises(UserError, match=r"^step must be an int >= 1"):
            check_pair_step(scene, 0)
        with pytest.raises(UserError, match=r"^step 10 passes the last frame .*choose step <= 9"):
            render_pair(scene, 0, step=10)

    def test_one_frame_scene_has_no_step_to_choose(self, scene):
        single = dataclasses.replace(scene, num_frames=1)
        for call in (lambda: render_pair(single, 0), lambda: next(render_sequence(single))):
            with pytest.raises(UserError, match="there are 1 of scene 'S4T1': no step fits") as error:
                call()
            assert "choose step" not in str(error.value)

    def test_frame_is_named(self, scene):
        assert check_pair_frame(scene, 8, 1) == 8
        with pytest.raises(UserError, match=r"^frame must be an int in \[0, 7\] .*step 2\), got 8"):
            check_pair_frame(scene, 8, 2)
        for bad in (-1, 9, 1.0, True):
            with pytest.raises(UserError, match=r"^frame must be an int in \[0, 8\]"):
                render_pair(scene, bad)
