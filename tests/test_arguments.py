"""torchflow.arguments: each rule's normalised value, and its one message naming the argument."""

from __future__ import annotations

import math

import pytest
import torch

from torchflow.arguments import (
    PAPER_SIZE,
    check_device,
    check_fits,
    check_frame,
    check_memory_limit,
    check_names,
    check_seed,
    check_size,
    check_step,
    check_supersample,
    is_int,
)
from torchflow.errors import UserError


class TestCheckSize:
    def test_returns_h_w_as_ints(self):
        assert check_size(PAPER_SIZE) == (480, 640) and check_size([24, 32]) == (24, 32)

    @pytest.mark.parametrize("bad", [(0, 640), (480,), "480x640", (480.0, 640), (True, 640), None])
    def test_bad_sizes_name_the_argument(self, bad):
        with pytest.raises(UserError, match=r"^crop must be \(H, W\)"):
            check_size(bad, "crop")

    def test_minimum(self):
        with pytest.raises(UserError, match="two ints >= 8"):
            check_size((4, 640), minimum=8)

    def test_a_size_that_cannot_fit_is_refused_with_the_memory_it_needs(self):
        with pytest.raises(UserError, match=r"size 20000x20000 \(H x W\) needs about 298.0 GiB"):
            check_size((20000, 20000), bytes_per_pixel=800, memory_limit=2**30)
        assert check_size((20000, 20000), bytes_per_pixel=800, memory_limit=math.inf) == (20000, 20000)


class TestCheckFitsAndMemoryLimit:
    def test_fits_below_the_limit_and_not_above(self):
        check_fits(2**20, "a frame", memory_limit=2**21)
        with pytest.raises(UserError, match="a frame needs about 0.0 GiB of working memory, but 0.0 GiB"):
            check_fits(2**21, "a frame", memory_limit=2**20)
        check_fits(2**80, "a frame", memory_limit=math.inf)

    @pytest.mark.parametrize("good", [None, 1, 2**40, math.inf])
    def test_memory_limit_forms(self, good):
        assert check_memory_limit(good) == good

    @pytest.mark.parametrize("bad", [0, -1, 1.5, "1G", True, math.nan])
    def test_bad_memory_limits(self, bad):
        with pytest.raises(UserError, match="memory_limit must be None, a positive int of bytes or math.inf"):
            check_memory_limit(bad)


class TestCheckStepAndFrame:
    def test_a_step_that_fits(self):
        assert check_step(3, frames=10) == 3 and check_step(4, frames=10, span=3) == 4
        assert check_step(99) == 99

    @pytest.mark.parametrize("bad", [0, -1, 1.0, True, "1"])
    def test_not_a_step(self, bad):
        with pytest.raises(UserError, match=r"^step must be an int >= 1"):
            check_step(bad)

    def test_a_step_past_the_last_frame_says_the_largest_that_fits(self):
        with pytest.raises(UserError, match=r"step 5 passes the last frame .* choose step <= 4"):
            check_step(5, frames=10, span=3)

    def test_too_few_frames_for_any_step(self):
        with pytest.raises(UserError, match="no step fits") as error:
            check_step(1, frames=1)
        assert "<= 0" not in str(error.value)

    def test_frame(self):
        assert check_frame(3, last=3) == 3
        for bad in (-1, 4, 1.0, True):
            with pytest.raises(UserError, match=r"frame must be an int in \[0, 3\] \(the last pair\)"):
                check_frame(bad, last=3, what="the last pair")


class TestSeedSupersampleDevice:
    def test_seed(self):
        assert check_seed(0) == 0 and check_seed(2**31 - 1) == 2**31 - 1
        for bad in (-1, 2**31, 1.0, True):
            with pytest.raises(UserError, match=r"seed must be an int in \[0, 2\*\*31\)"):
                check_seed(bad)

    def test_supersample(self):
        assert [check_supersample(k) for k in (1, 2, 4)] == [1, 2, 4]
        for bad in (3, 0, 2.0, True):
            with pytest.raises(UserError, match="supersample must be one of 1, 2, 4"):
                check_supersample(bad)

    def test_device(self):
        assert check_device(None) == torch.device("cpu") and check_device("cpu") == torch.device("cpu")
        with pytest.raises(UserError, match="device must be None, 'cpu', 'cuda' or a torch.device"):
            check_device("gpu0")
        if not torch.cuda.is_available():
            with pytest.raises(UserError, match="no CUDA device is available"):
                check_device("cuda")

    def test_is_int(self):
        assert is_int(3) and not is_int(True) and not is_int(3.0)


class TestCheckNames:
    def test_deduplicated_in_order(self):
        assert check_names(["mask", "flow", "mask"], "outputs", ["flow", "mask"]) == ("mask", "flow")

    def test_empty_string_and_unknown(self):
        with pytest.raises(UserError, match="methods is empty; choose at least one of a, b"):
            check_names([], "methods", ["a", "b"])
        with pytest.raises(UserError, match="got the string 'flow'"):
            check_names("flow", "outputs", ["flow"])
        with pytest.raises(UserError, match=r"unknown names \['flw'\] \(did you mean 'flow'\?\)"):
            check_names(["flw"], "outputs", ["flow", "mask"])
