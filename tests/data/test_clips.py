"""Tests of SyntheticDrivingDataset(clip=N): clips of consecutive frames, each frame rendered once, every
pair of a clip equal to the pair sample, one augmentation per clip, determinism across workers."""

from __future__ import annotations

import pytest
import torch
from torch.utils.data import DataLoader

import torchflow.view as view_module
from tests.data.test_dataset import assert_samples_equal
from torchflow.data.augment import Augment, augment_generator, flip_sample
from torchflow.data.dataset import SyntheticDrivingDataset, worker_init
from torchflow.data.photometric import jitter_frames, jitter_images
from torchflow.data.samples import render_clip, render_sample
from torchflow.errors import UserError
from torchflow.scene import presets
from torchflow.scene.random_scenes import RandomRanges, random_pair

SIZE = (24, 32)
PAIR_KEYS = ("flow", "valid", "mask", "depth", "object_id", "flow_backward", "valid_backward")
ALL = ("image1", "image2", *PAIR_KEYS, "intrinsics", "world_T_camera")
GEOMETRY = (*PAIR_KEYS, "intrinsics", "world_T_camera")
AUGMENT = Augment(
    crop=(20, 28), zoom=(0.9, 1.3), flip=0.5, gain=(0.8, 1.2), brightness=(0.7, 1.3), contrast=(0.6, 1.4),
    saturation=(0.5, 1.5), hue_deg=(-20.0, 20.0), noise_sigma=(0.0, 0.03), defocus_sigma=(0.0, 1.0), seed=5,
)  # fmt: skip


def paper(clip=None, outputs=ALL, sequences=("S4T2", "complex-S1T3"), supersample=1, **kwargs):
    return SyntheticDrivingDataset(
        sequences=sequences, outputs=outputs, size=SIZE, supersample=supersample, clip=clip, **kwargs
    )


def random(clip=None, outputs=ALL, **kwargs):
    return SyntheticDrivingDataset(
        "random", length=12, seed=4, outputs=outputs, size=SIZE, supersample=1, clip=clip, **kwargs
    )


def assert_pair_of_clip(clip: dict, j: int, pair: dict):
    """Pair j of a clip sample is the pair sample, bit for bit, for every key the pair has."""
    for key, value in pair.items():
        if key == "image1":
            assert torch.equal(clip["images"][j], value), key
        elif key == "image2":
            assert torch.equal(clip["images"][j + 1], value), key
        elif key == "intrinsics":
            assert torch.equal(clip["intrinsics"], value), key
        elif key == "world_T_camera":
            assert torch.equal(clip["world_T_camera"][j : j + 2], value), key
        elif key != "meta":
            assert torch.equal(clip[key][j], value), key


class TestClipIndexing:
    def test_length_and_locate_cover_every_clip_that_fits(self):
        data = paper(clip=4, sequences=None)
        expected = sum(
            (presets.COMPLEX_FRAMES if n.startswith("complex-") else presets.FRAMES[int(n[1])]) - 3
            for n in presets.PAPER_SEQUENCES
        )
        assert len(data) == expected == 4 * (37 + 17 + 10 + 7) + 16 * 7
        assert data.locate(0) == ("S1T1", 0)
        assert data.locate(36) == ("S1T1", 36)  # frames 36-39, the last of S1T1's 40
        assert data.locate(37) == ("S1T2", 0)
        assert data.locate(-1) == ("complex-S4T4", 6)
        frames = {n: presets.COMPLEX_FRAMES if n.startswith("complex-") else presets.FRAMES[int(n[1])]
                  for n in presets.PAPER_SEQUENCES}  # fmt: skip
        every = [(name, t) for name in presets.PAPER_SEQUENCES for t in range(frames[name] - 3)]
        assert [data.locate(i) for i in range(len(data))] == every

    def test_clip_of_two_indexes_as_pairs(self):
        pairs, clips = paper(), paper(clip=2)
        assert len(pairs) == len(clips) == 9 + 9
        assert [pairs.locate(i) for i in range(18)] == [clips.locate(i) for i in range(18)]

    def test_whole_sequence_is_one_clip(self):
        data = paper(clip=10, outputs=("flow",), sequences=["S4T1", "complex-S2T2"])
        assert len(data) == 2 and data.locate(1) == ("complex-S2T2", 0)
        assert data[1]["flow"].shape == (9, 2, *SIZE)
        with pytest.raises(IndexError):
            data[2]


class TestClipSamples:
    def test_keys_shapes_and_dtypes(self):
        sample = paper(clip=5)[11]
        n = 5
        assert set(sample) == {"images", *PAIR_KEYS, "intrinsics", "world_T_camera", "meta"}
        assert sample["images"].shape == (n, 3, *SIZE) and sample["images"].dtype == torch.float32
        assert 0 <= sample["images"].min() and sample["images"].max() <= 1
        for key in ("flow", "flow_backward"):
            assert sample[key].shape == (n - 1, 2, *SIZE) and sample[key].dtype == torch.float32
            assert torch.isfinite(sample[key]).all()
        for key, dtype in (("valid", torch.bool), ("valid_backward", torch.bool), ("mask", torch.uint8),
                           ("depth", torch.float32), ("object_id", torch.int64)):  # fmt: skip
            assert sample[key].shape == (n - 1, *SIZE) and sample[key].dtype == dtype, key
        assert sample["intrinsics"].shape == (3, 3) and sample["world_T_camera"].shape == (n, 4, 4)
        assert sample["meta"] == {"sequence": "complex-S1T3", "frame": 5, "speed": 1, "texture": 3,
                                  "complex": True}  # fmt: skip

    @pytest.mark.parametrize("supersample", [1, 2])
    def test_paper_clip_pairs_are_the_pair_samples_bit_for_bit(self, supersample):
        pairs, clips = paper(supersample=supersample), paper(clip=4, supersample=supersample)
        # S4T2 from frames 0, 5 and 6 (its last clip), complex-S1T3 from 0 and 6 (its last)
        probes = {0: ("S4T2", 0), 5: ("S4T2", 5), 6: ("S4T2", 6)}
        probes.update({7: ("complex-S1T3", 0), 13: ("complex-S1T3", 6)})
        for index, expected in probes.items():
            name, frame = clips.locate(index)
            assert (name, frame) == expected
            clip = clips[index]
            first = pairs.sequences.index(name) * 9 + frame  # both sequences have 9 pairs
            for j in range(3):
                assert pairs.locate(first + j) == (name, frame + j)
                assert_pair_of_clip(clip, j, pairs[first + j])
            assert clip["meta"] == pairs[first]["meta"]

    def test_random_clip_starts_with_pair_sample_and_follows_its_scene(self):
        pairs, clips = random(), random(clip=3)
        for index in (2, 7):
            clip = clips[index]
            assert_pair_of_clip(clip, 0, pairs[index])
            assert clip["meta"] == pairs[index]["meta"]
            scene, frame, meta = clips.pair_scene(index)
            assert scene.num_frames == frame + 3 and meta == pairs.pair_scene(index)[2]
            second = render_sample(scene, frame + 1, ALL, meta, supersample=1)
            assert_pair_of_clip(clip, 1, second)

    def test_images_asked_by_any_image_name(self):
        for outputs in (("images", "flow"), ("image1", "flow"), ("image2", "images", "flow")):
            sample = random(clip=3, outputs=outputs)[1]
            assert set(sample) == {"images", "flow", "meta"} and sample["images"].shape == (3, 3, *SIZE)
        with pytest.raises(ValueError, match="images"):
            random(outputs=("images", "flow"))  # a pair has image1 and image2

    def test_each_frame_is_rasterised_once(self, monkeypatch):
        calls = []
        real = view_module.rasterize
        monkeypatch.setattr(view_module, "rasterize", lambda *a, **k: calls.append(1) or real(*a, **k))
        scene = presets.paper_sequence("S4T1", size=SIZE)
        meta = {"sequence": "S4T1", "frame": 2}
        outputs = ("image1", "image2", "flow", "valid", "flow_backward", "valid_backward")
        sample = render_clip(scene, 2, 5, outputs, meta, supersample=1)
        assert len(calls) == 5 and sample["images"].shape[0] == 5 and sample["meta"] == meta

    def test_deterministic_across_instances_and_order(self):
        a, b = random(clip=3, augment=AUGMENT), random(clip=3, augment=AUGMENT)
        forward = [a[i] for i in (1, 4, 9)]
        backward = [b[i] for i in (9, 4, 1)][::-1]
        for x, y in zip(forward, backward, strict=True):
            assert_samples_equal(x, y)


class TestClipAugmentation:
    @pytest.mark.parametrize("make", [paper, random])
    def test_clip_of_two_is_the_augmented_pair_sample_bit_for_bit(self, make):
        for per_frame in (False, True):
            augment = Augment(**{**AUGMENT.__dict__, "colour_per_frame": per_frame})
            pairs, clips = make(augment=augment), make(clip=2, augment=augment)
            flips = set()
            for index in (0, 3, 8):
                assert clips.augment_params(index) == pairs.augment_params(index)
                clip, pair = clips[index], pairs[index]
                flips.add(pair["meta"]["augment"]["flip"])
                assert clip["meta"] == pair["meta"]
                assert_pair_of_clip(clip, 0, pair)
            assert flips == {False, True}

    def test_geometry_is_each_pair_augmented_with_the_clip_params(self):
        clips = random(clip=4, augment=AUGMENT)
        geometric = Augment(crop=AUGMENT.crop, zoom=AUGMENT.zoom, flip=AUGMENT.flip, seed=AUGMENT.seed)
        plain_images = random(clip=4, augment=geometric, outputs=("images",))
        flips = set()
        for index in (0, 3, 8):
            clip, params = clips[index], clips.augment_params(index)
            flips.add(params.flip)
            assert clip["images"].shape == (4, 3, *AUGMENT.crop)
            assert clip["meta"]["augment"] == params.meta()
            scene, frame, meta = clips.pair_scene(index)
            camera = AUGMENT.camera(scene.intrinsics, params)
            for j in range(3):
                pair = render_sample(scene.with_intrinsics(camera), frame + j, ALL, meta, supersample=1)
                if params.flip:
                    pair = flip_sample(pair, AUGMENT.crop[1])
                images = {key: pair.pop(key) for key in ("image1", "image2")}
                assert_pair_of_clip(clip, j, pair)
                assert_pair_of_clip(plain_images[index], j, images)
        assert flips == {False, True}

    def test_photometric_jitter_once_per_clip(self):
        shared = Augment(**{**AUGMENT.__dict__, "flip": 0.0})
        own = Augment(**{**shared.__dict__, "colour_per_frame": True})
        params = shared.draw(augment_generator(5, 2), SIZE, frames=4)
        mine = own.draw(augment_generator(5, 2), SIZE, frames=4)
        pair = own.draw(augment_generator(5, 2), SIZE)
        assert len(params.gain) == len(mine.hue_deg) == 4 and len(pair.gain) == 2
        assert len(set(params.gain)) == 1 and len(set(params.hue_deg)) == 1
        assert len(set(mine.gain)) == 4 and len(set(mine.contrast)) == 4
        assert mine.gain[:2] == pair.gain and mine.hue_deg[:2] == pair.hue_deg  # frames 0, 1 as a pair's
        assert (mine.zoom, mine.offset, mine.noise_sigma, mine.defocus_sigma) == (
            pair.zoom, pair.offset, pair.noise_sigma, pair.defocus_sigma
        )  # fmt: skip
        jittered = random(clip=4, augment=own, outputs=("images", "flow", "valid"))[6]
        geometric = Augment(crop=own.crop, zoom=own.zoom, seed=own.seed)  # the same draws, no jitter
        plain = random(clip=4, outputs=("images", "flow", "valid"), augment=geometric)[6]
        assert torch.equal(jittered["flow"], plain["flow"]) and torch.equal(jittered["valid"], plain["valid"])
        assert (jittered["images"] - plain["images"]).abs().mean(dim=(1, 2, 3)).min() > 1e-3


class TestJitterFrames:
    def test_two_frames_are_jitter_images(self):
        gen = torch.Generator().manual_seed(2)
        images = [torch.rand(3, 9, 11, generator=gen) for _ in range(2)]
        photometric = {**AUGMENT.__dict__, "crop": None, "zoom": (1.0, 1.0)}
        params = Augment(**photometric).draw(augment_generator(0, 4), (9, 11))
        expected = jitter_images(*images, params, augment_generator(1, 1))
        got = jitter_frames(torch.stack(images), params, augment_generator(1, 1))
        assert all(torch.equal(g, e) for g, e in zip(got, expected, strict=True))

    def test_contrast_about_the_clip_mean(self):
        gen = torch.Generator().manual_seed(3)
        images = [torch.rand(3, 8, 10, generator=gen, dtype=torch.float64) * s for s in (1.0, 0.5, 0.8)]
        luma = torch.tensor([0.299, 0.587, 0.114], dtype=torch.float64)
        greys = [torch.einsum("c,chw->hw", luma, x).mean() for x in images]
        for per_frame in (False, True):
            params = Augment(contrast=(0.5, 0.5), colour_per_frame=per_frame).draw(
                augment_generator(0, 0), (8, 10), frames=3
            )
            got = jitter_frames(images, params, augment_generator(0, 0))
            for k, image in enumerate(images):
                mean = greys[k] if per_frame else sum(greys) / 3
                torch.testing.assert_close(got[k], mean + 0.5 * (image - mean), rtol=0, atol=1e-12)

    def test_noise_independent_per_frame_and_missing_frames(self):
        image = torch.full((3, 48, 48), 0.5)
        params = Augment(noise_sigma=(0.02, 0.02)).draw(augment_generator(0, 1), (48, 48), frames=3)
        got = jitter_frames([image, None, image], params, augment_generator(0, 1))
        assert got[1] is None
        d0, d2 = (got[0] - 0.5).flatten().double(), (got[2] - 0.5).flatten().double()
        assert d0.std() == pytest.approx(0.02, rel=0.05) and d2.std() == pytest.approx(0.02, rel=0.05)
        assert abs(torch.corrcoef(torch.stack((d0, d2)))[0, 1]) < 0.05
        full = jitter_frames([image, image, image], params, augment_generator(0, 1))
        assert torch.equal(full[0], got[0]) and torch.equal(full[2], got[2])  # the stream skips nothing

    def test_frame_count_must_match_the_draws(self):
        params = Augment().draw(augment_generator(0, 0), (8, 8), frames=3)
        with pytest.raises(UserError, match="images has 2 frames"):
            jitter_frames([torch.zeros(3, 8, 8)] * 2, params, augment_generator(0, 0))


class TestClipDataLoader:
    def test_two_workers_give_the_clips_of_indexing_in_process(self):
        for data in (random(clip=3, augment=AUGMENT, outputs=("images", "flow", "valid", "world_T_camera")),
                     paper(clip=3, outputs=("images", "flow_backward", "mask"))):  # fmt: skip
            indices = [0, 5, 9, 10]
            expected = [data[i] for i in indices]
            loader = DataLoader(
                data, batch_size=2, sampler=indices, num_workers=2, worker_init_fn=worker_init
            )
            batches = list(loader)
            for key in expected[0]:
                if key == "meta":
                    continue
                got = torch.cat([batch[key] for batch in batches])
                assert got.shape[:2] == (4, expected[0][key].shape[0]), key
                assert torch.equal(got, torch.stack([sample[key] for sample in expected])), key
            assert [f for batch in batches for f in batch["meta"]["frame"].tolist()] == [
                sample["meta"]["frame"] for sample in expected
            ]


class TestClipExceptions:
    @pytest.mark.parametrize("clip", [1, 0, -3, 2.0, True, "3"])
    def test_bad_clip_values_name_clip(self, clip):
        with pytest.raises(UserError, match="clip must be None"):
            paper(clip=clip)
        with pytest.raises(UserError, match="clip must be None"):
            random(clip=clip)

    def test_clip_longer_than_a_sequence(self):
        with pytest.raises(UserError, match=r"clip 11 is longer than sequences \['S4T2', 'complex-S1T3'\]"):
            paper(clip=11)
        with pytest.raises(UserError, match="clip 14 is longer than sequences"):
            paper(clip=14, sequences=None)
        assert len(paper(clip=13, sequences=["S3T1", "S1T1"])) == 1 + 28

    def test_frames_of_the_draws_and_scenes(self):
        with pytest.raises(UserError, match="frames must be an int >= 2"):
            Augment().draw(augment_generator(0, 0), SIZE, frames=1)
        with pytest.raises(UserError, match="frames must be an int >= 2"):
            random_pair(0, 0, RandomRanges(), SIZE, frames=1)
