"""The random preset's draws: named, taken in a fixed order from one generator per (seed, index)."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from torchflow.caches import clear_caches
from torchflow.scene import presets
from torchflow.scene.random_scenes import MAX_VEHICLES, RANDOM_FACTORS, PairDraws, RandomRanges, random_pair

SIZE = (24, 32)


def positional_uniforms(seed: int, index: int) -> tuple[list, float, list, list]:
    """The four vectors of uniforms as drawn before they had names: the draws' reference."""
    gen = torch.Generator().manual_seed((index + seed * 0x9E3779B1) % 2**32)
    paper = torch.rand(12, generator=gen, dtype=torch.float64).tolist()
    baseline = float(torch.rand(1, generator=gen, dtype=torch.float64))
    world = torch.rand(4 + 2 * MAX_VEHICLES + 2 * (MAX_VEHICLES - 2), generator=gen, dtype=torch.float64)
    factors = torch.rand(len(RANDOM_FACTORS), generator=gen, dtype=torch.float64).tolist()
    return paper, baseline, world.tolist(), factors


class TestPairDraws:
    @pytest.mark.parametrize(("seed", "index"), [(0, 0), (7, 2), (2**31 - 1, 123456)])
    def test_each_name_is_its_uniform(self, seed, index):
        draws = PairDraws.take(seed, index)
        paper, baseline, world, factors = positional_uniforms(seed, index)
        named = [getattr(draws, f.name) for f in dataclasses.fields(PairDraws)[:12]]
        assert named == paper
        assert (draws.speed, draws.phase, draws.crossing_speed) == (paper[0], paper[7], paper[11])
        assert draws.baseline == baseline
        assert (draws.sun_elevation, draws.sun_azimuth, draws.camera_height, draws.fov) == tuple(world[:4])
        assert draws.vehicle_scales == tuple(world[4 : 4 + MAX_VEHICLES])
        assert draws.vehicle_paints == tuple(world[4 + MAX_VEHICLES : 4 + 2 * MAX_VEHICLES])
        assert draws.movers == tuple(world[4 + 2 * MAX_VEHICLES :]) and len(draws.movers) == 8
        assert draws.factors == tuple(factors)

    def test_a_function_of_seed_and_index(self):
        assert PairDraws.take(3, 5) == PairDraws.take(3, 5)
        assert PairDraws.take(3, 5) != PairDraws.take(3, 6) != PairDraws.take(4, 5)


class TestRandomPair:
    def test_the_scene_follows_the_named_draws(self):
        ranges = RandomRanges(vehicles=(2, 2), fog=(0.0, 0.1))
        scene, frame, meta = random_pair(11, 4, ranges, SIZE)
        draws = PairDraws.take(11, 4)
        speed = ranges.speed_mps[0] + (ranges.speed_mps[1] - ranges.speed_mps[0]) * draws.speed
        assert meta["speed"] == speed / presets.S1_SPEED
        assert frame == min(int(draws.phase * 10), 9) and scene.num_frames == frame + 2
        assert scene.factors.fog.density == 0.1 * draws.factors[RANDOM_FACTORS.index("fog")]
        oncoming = scene.objects[1].trajectory
        assert oncoming.velocity[0] == -(3.0 + 7.0 * draws.oncoming_speed)
        assert scene.intrinsics.size == SIZE

    def test_clearing_the_caches_changes_nothing(self):
        first, _, _ = random_pair(5, 1, RandomRanges(vehicles=(2, 2)), SIZE)
        clear_caches()
        again, _, _ = random_pair(5, 1, RandomRanges(vehicles=(2, 2)), SIZE)
        for a, b in zip(first.objects, again.objects, strict=True):
            assert a.mesh is not b.mesh and torch.equal(a.mesh.verts, b.mesh.verts)
            assert torch.equal(a.mesh.faces, b.mesh.faces)

    @pytest.mark.parametrize("seed", [-1, 2**31, 1.5, True])
    def test_bad_seed_names_it(self, seed):
        with pytest.raises(ValueError, match=r"seed must be an int in \[0, 2\*\*31\)"):
            random_pair(seed, 0, RandomRanges(), SIZE)

    def test_bad_size_names_it(self):
        with pytest.raises(ValueError, match="size"):
            random_pair(0, 0, RandomRanges(), (0, 32))
