"""Tests of torchflow.data.dataset: the paper-preset Dataset, its DataLoader behaviour, and make_pair."""

from __future__ import annotations

import pickle
import time

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch.utils.data import DataLoader, DistributedSampler

from torchflow import render_pair
from torchflow.data.augment import Augment
from torchflow.data.dataset import PAPER_LENGTH, SyntheticDrivingDataset, worker_init
from torchflow.data.samples import make_pair
from torchflow.scene import presets
from torchflow.scene.random_scenes import RandomRanges, make_pair_scene, random_pair

SIZE = (48, 64)
PROBES = [0, 100, 316, 459]  # S1T1 frame 0, S3T1 frame 2, complex-S1T1 frame 0, complex-S4T4 frame 8


@pytest.fixture(scope="module")
def dataset():
    return SyntheticDrivingDataset(size=SIZE, supersample=1)


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def assert_samples_equal(a: dict, b: dict):
    assert a.keys() == b.keys()
    for key in a:
        if key == "meta":
            assert a[key] == b[key]
        else:
            assert torch.equal(a[key], b[key]), key


class TestSyntheticDrivingDataset:
    def test_length_and_order(self, dataset):
        expected = sum(
            (presets.COMPLEX_FRAMES if n.startswith("complex-") else presets.FRAMES[int(n[1])]) - 1
            for n in presets.PAPER_SEQUENCES
        )
        assert len(dataset) == PAPER_LENGTH == expected == 460
        assert dataset.locate(0) == ("S1T1", 0)
        assert dataset.locate(38) == ("S1T1", 38)
        assert dataset.locate(39) == ("S1T2", 0)
        assert dataset.locate(316) == ("complex-S1T1", 0)
        assert dataset.locate(-1) == ("complex-S4T4", 8)

    def test_subset(self):
        subset = SyntheticDrivingDataset(sequences=["S4T2", "complex-S2T3"], size=SIZE)
        assert len(subset) == 9 + 9
        assert subset.locate(9) == ("complex-S2T3", 0)
        assert SyntheticDrivingDataset(sequences="S2T1").locate(18) == ("S2T1", 18)

    def test_exceptions(self, dataset):
        with pytest.raises(ValueError, match="S5T1"):
            SyntheticDrivingDataset(sequences=["S1T1", "S5T1"])
        with pytest.raises(ValueError, match="preset must be one of 'paper', 'random', 'scenes'"):
            SyntheticDrivingDataset(preset="kitti")
        with pytest.raises(ValueError, match="only to preset='random'"):
            SyntheticDrivingDataset(length=10)
        with pytest.raises(ValueError, match="outputs has unknown names"):
            SyntheticDrivingDataset(outputs=("flow", "normals"))
        with pytest.raises(ValueError, match="size"):
            SyntheticDrivingDataset(size=(48, 0))
        with pytest.raises(IndexError):
            dataset[460]

    def test_default_sample(self, dataset):
        sample = dataset[PROBES[2]]
        assert set(sample) == {"image1", "image2", "flow", "valid", "meta"}
        for key in ("image1", "image2"):
            assert sample[key].shape == (3, *SIZE) and sample[key].dtype == torch.float32
            assert 0 <= sample[key].min() and sample[key].max() <= 1
        assert sample["flow"].shape == (2, *SIZE) and sample["flow"].dtype == torch.float32
        assert sample["valid"].shape == SIZE and sample["valid"].dtype == torch.bool
        assert sample["meta"] == {
            "sequence": "complex-S1T1",
            "frame": 0,
            "speed": 1,
            "texture": 1,
            "complex": True,
        }

    def test_flow_is_render_pair_with_zero_where_invalid(self, dataset):
        sample = dataset[PROBES[1]]
        name, frame = dataset.locate(PROBES[1])
        pair = render_pair(presets.paper_sequence(name, size=SIZE), frame)
        assert torch.equal(sample["valid"], pair["valid"])
        assert torch.isfinite(sample["flow"]).all()
        assert (sample["flow"][:, ~sample["valid"]] == 0).all()
        assert torch.equal(sample["flow"][:, sample["valid"]], pair["flow"][:, pair["valid"]])
        assert 0.3 < sample["valid"].float().mean() < 1

    def test_optional_outputs(self):
        outputs = (
            "flow",
            "mask",
            "depth",
            "object_id",
            "flow_backward",
            "valid_backward",
            "intrinsics",
            "world_T_camera",
        )
        data = SyntheticDrivingDataset(sequences=["complex-S2T2"], outputs=outputs, size=SIZE)
        sample = data[3]
        assert set(sample) == {
            "flow", "mask", "depth", "object_id", "flow_backward", "valid_backward", "intrinsics",
            "world_T_camera", "meta",
        }  # fmt: skip
        assert sample["mask"].dtype == torch.uint8 and sample["mask"].shape == SIZE
        assert sample["depth"].shape == SIZE and torch.isinf(sample["depth"][sample["mask"] == 1]).all()
        assert set(sample["object_id"].unique().tolist()) <= {-1, 0, 1, 2}
        assert torch.isfinite(sample["flow_backward"]).all()
        assert (sample["flow_backward"][:, ~sample["valid_backward"]] == 0).all()
        assert sample["intrinsics"].shape == (3, 3) and sample["intrinsics"][0, 2] == SIZE[1] / 2
        scene = presets.paper_sequence("complex-S2T2", size=SIZE)
        assert torch.equal(
            sample["world_T_camera"], torch.stack((scene.camera_pose(3), scene.camera_pose(4)))
        )

    def test_deterministic_across_instances(self, dataset):
        other = SyntheticDrivingDataset(size=SIZE, supersample=1)
        for index in PROBES[2:]:
            assert_samples_equal(dataset[index], other[index])

    def test_getitems(self, dataset):
        samples = dataset.__getitems__(PROBES[:2])
        assert len(samples) == 2
        assert_samples_equal(samples[1], dataset[PROBES[1]])

    def test_pickle_stays_small(self, dataset):
        dataset[0]
        dataset[PROBES[3]]
        blob = pickle.dumps(dataset)
        assert len(blob) < 10_000
        assert_samples_equal(pickle.loads(blob)[0], dataset[0])

    def test_dataloader_workers_and_batches(self, dataset):
        expected = [dataset[i] for i in PROBES]
        loader = DataLoader(dataset, batch_size=1, sampler=PROBES, num_workers=2, worker_init_fn=worker_init)
        for batch, sample in zip(loader, expected, strict=True):
            for key in ("image1", "image2", "flow", "valid"):
                assert torch.equal(batch[key][0], sample[key]), key
            assert batch["meta"]["sequence"] == [sample["meta"]["sequence"]]
        loader = DataLoader(dataset, batch_size=3, sampler=PROBES[:3], num_workers=0)
        (batch,) = list(loader)
        for key in ("image1", "image2", "flow", "valid"):
            assert torch.equal(batch[key], torch.stack([s[key] for s in expected[:3]])), key
        assert batch["meta"]["frame"].tolist() == [s["meta"]["frame"] for s in expected[:3]]

    def test_distributed_sampler_ranks_cover_once(self, dataset):
        ranks = [list(DistributedSampler(dataset, num_replicas=2, rank=r, shuffle=False)) for r in (0, 1)]
        assert len(ranks[0]) == len(ranks[1]) == len(dataset) // 2
        assert sorted(ranks[0] + ranks[1]) == list(range(len(dataset)))


DISTRIBUTED = dict(length=10, seed=2, size=(16, 24), supersample=1, outputs=("flow", "valid"))
DISTRIBUTED_AUGMENT = Augment(crop=(12, 20), flip=0.5, seed=3)


def _distributed_rank(rank: int, world_size: int, store: str, out_dir: str) -> None:
    """One rank of the two-process DistributedSampler test: load its share, gather what every rank saw."""
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=world_size, init_method=f"file://{store}")
    try:
        data = SyntheticDrivingDataset("random", augment=DISTRIBUTED_AUGMENT, **DISTRIBUTED)
        sampler = DistributedSampler(data, shuffle=True, seed=11)  # rank and world size from the group
        sampler.set_epoch(1)
        batches = list(DataLoader(data, batch_size=2, sampler=sampler))
        seen = {
            "rank": rank,
            "indices": list(sampler),
            "sequences": [name for batch in batches for name in batch["meta"]["sequence"]],
        }
        gathered = [None] * world_size
        dist.all_gather_object(gathered, seen)
        flow = torch.cat([batch["flow"] for batch in batches])
        valid = torch.cat([batch["valid"] for batch in batches])
        torch.save({"gathered": gathered, "flow": flow, "valid": valid}, f"{out_dir}/rank{rank}.pt")
    finally:
        dist.destroy_process_group()


class TestDistributed:
    def test_two_gloo_ranks_cover_the_dataset_once_with_the_same_samples(self, tmp_path):
        if not (dist.is_available() and dist.is_gloo_available()):
            pytest.skip("torch.distributed with the gloo backend is not available in this torch build")
        mp.spawn(_distributed_rank, args=(2, str(tmp_path / "store"), str(tmp_path)), nprocs=2, join=True)
        results = [torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1)]
        gathered = results[0]["gathered"]
        assert results[1]["gathered"] == gathered and [g["rank"] for g in gathered] == [0, 1]
        indices = gathered[0]["indices"] + gathered[1]["indices"]
        assert len(gathered[0]["indices"]) == len(gathered[1]["indices"]) == 5
        assert sorted(indices) == list(range(10))  # every index exactly once
        assert indices != list(range(10))  # shuffled
        single = SyntheticDrivingDataset("random", augment=DISTRIBUTED_AUGMENT, **DISTRIBUTED)
        for seen, result in zip(gathered, results, strict=True):
            assert seen["sequences"] == [f"random-2-{i}" for i in seen["indices"]]
            expected = [single[i] for i in seen["indices"]]
            assert torch.equal(result["flow"], torch.stack([s["flow"] for s in expected]))
            assert torch.equal(result["valid"], torch.stack([s["valid"] for s in expected]))


class TestRandomPreset:
    def test_sample_depends_only_on_seed_and_index(self):
        short = SyntheticDrivingDataset("random", length=8, seed=5, size=SIZE, supersample=1)
        long = SyntheticDrivingDataset("random", length=100, seed=5, size=SIZE, supersample=1)
        other_seed = SyntheticDrivingDataset("random", length=8, seed=6, size=SIZE, supersample=1)
        assert len(short) == 8 and len(long) == 100
        long[50]
        assert_samples_equal(short[7], long[7])
        assert short[7]["meta"]["sequence"] == "random-5-7"
        assert not torch.equal(short[7]["image1"], other_seed[7]["image1"])

    def test_scenes_follow_the_ranges(self):
        ranges = RandomRanges.classic(
            speed_mps=(3.0, 4.0), texture=(2, 2), vehicles=(2, 2), building_seed=(7, 7)
        )
        data = SyntheticDrivingDataset("random", length=50, ranges=ranges, size=SIZE)
        for index in range(0, 50, 7):
            scene, frame, meta = data.pair_scene(index)
            assert [o.object_id for o in scene.objects] == [0, 1, 2] and meta["complex"]
            assert 3.0 <= scene.camera.trajectory.speed <= 4.0 and meta["texture"] == 2
            assert 0 <= frame < presets.PERTURBATION_PERIOD_FRAMES and frame == scene.num_frames - 2
        plain = SyntheticDrivingDataset(
            "random", length=5, ranges=RandomRanges.classic(vehicles=(0, 0)), size=SIZE
        )
        assert len(plain.pair_scene(3)[0].objects) == 1

    def test_exceptions(self):
        with pytest.raises(ValueError, match="length"):
            SyntheticDrivingDataset("random")
        with pytest.raises(ValueError, match="sequences"):
            SyntheticDrivingDataset("random", length=4, sequences=["S1T1"])
        with pytest.raises(ValueError, match="RandomRanges.vehicles"):
            RandomRanges(vehicles=(0, 7))
        with pytest.raises(ValueError, match="RandomRanges.speed_mps"):
            RandomRanges(speed_mps=(5.0, 1.0))


class TestMakePair:
    @pytest.mark.parametrize("motion", ["forward", "rotation", "static"])
    def test_flow_equals_render_pair(self, motion):
        sample = make_pair(motion=motion, seed=3)
        pair = render_pair(make_pair_scene(motion=motion, seed=3), 0, outputs=("flow", "valid"))
        assert set(sample) == {"image1", "image2", "flow", "valid", "meta"}
        assert sample["image1"].shape == (3, 64, 64) and sample["flow"].shape == (2, 64, 64)
        assert torch.equal(sample["valid"], pair["valid"])
        assert torch.equal(sample["flow"], pair["flow"].nan_to_num(0.0))
        assert 0.2 < sample["valid"].float().mean() < 0.9
        assert (sample["flow"].abs().amax() > 0.5) == (motion != "static")

    def test_rotation_flow_is_the_homography(self):
        sample = make_pair(
            size=(32, 48), motion="rotation", outputs=("flow", "valid", "intrinsics", "world_T_camera")
        )
        k, poses = sample["intrinsics"], sample["world_T_camera"]
        camera1_T_camera0 = torch.linalg.solve(poses[1], poses[0])
        assert camera1_T_camera0[:3, 3].abs().max() < 1e-12
        rows, cols = torch.meshgrid(torch.arange(32.0), torch.arange(48.0), indexing="ij")
        pixels = torch.stack((cols + 0.5, rows + 0.5, torch.ones_like(rows))).to(torch.float64).view(3, -1)
        moved = k @ camera1_T_camera0[:3, :3] @ torch.linalg.solve(k, pixels)
        expected = (moved[:2] / moved[2] - pixels[:2]).view(2, 32, 48).to(torch.float32)
        valid = sample["valid"]
        torch.testing.assert_close(sample["flow"][:, valid], expected[:, valid], atol=1e-3, rtol=0)

    def test_fast(self, one_thread):
        make_pair()
        times = []
        for _ in range(5):
            start = time.perf_counter()
            make_pair()
            times.append(time.perf_counter() - start)
        assert sorted(times)[2] < 0.1

    def test_docstring_example(self):
        sample = make_pair(size=(32, 48), motion="rotation")
        assert sample["flow"].shape == (2, 32, 48) and torch.isfinite(sample["flow"]).all()
        assert (sample["flow"][:, ~sample["valid"]] == 0).all()
        assert sample["meta"] == {"sequence": "make_pair-rotation", "frame": 0, "speed": 0, "texture": 1,
                                  "complex": False}  # fmt: skip

    def test_exceptions(self):
        with pytest.raises(ValueError, match="motion"):
            make_pair(motion="sideways")
        with pytest.raises(ValueError, match="outputs"):
            make_pair(outputs=("flow", "normals"))


class TestStereo:
    def test_samples_are_render_pair_with_zeros_for_nan(self):
        outputs = (
            "disparity",
            "disparity_next",
            "disparity_valid",
            "scene_flow",
            "points",
            "class_id",
            "objects",
        )
        data = SyntheticDrivingDataset(sequences=["complex-S2T2"], outputs=outputs, size=SIZE, baseline=0.54)
        sample = data[2]
        assert set(sample) == {*outputs, "meta"} and sample["meta"]["baseline"] == 0.54
        scene = presets.paper_sequence("complex-S2T2", size=SIZE, baseline=0.54)
        pair = render_pair(scene, 2, outputs=(*outputs, "valid"))
        for name in ("disparity", "disparity_next", "points", "scene_flow"):
            assert torch.equal(sample[name], pair[name].nan_to_num(nan=0.0)), name
        assert bool((sample["scene_flow"][:, ~pair["valid"]] == 0).all())
        assert torch.equal(sample["disparity_valid"], pair["disparity_valid"])
        assert torch.equal(sample["class_id"], pair["class_id"])
        assert sample["objects"]["name"] == ["street", "oncoming", "crossing"]

    def test_random_preset_draws_or_fixes_the_baseline(self):
        drawn = SyntheticDrivingDataset(
            "random", length=4, size=SIZE, ranges=RandomRanges(baseline=(0.4, 0.6)), outputs=("disparity",)
        )
        scene, _, meta = drawn.pair_scene(1)
        assert 0.4 <= scene.baseline <= 0.6 and meta["baseline"] == scene.baseline
        fixed = SyntheticDrivingDataset("random", length=4, size=SIZE, baseline=0.3, outputs=("disparity",))
        assert fixed.pair_scene(1)[0].baseline == 0.3
        assert SyntheticDrivingDataset("random", length=4, size=SIZE).pair_scene(1)[0].baseline is None

    def test_exceptions(self):
        with pytest.raises(ValueError, match="stereo camera"):
            SyntheticDrivingDataset(outputs=("flow", "disparity"))
        with pytest.raises(ValueError, match="baseline must be"):
            SyntheticDrivingDataset(baseline=-0.5)
        with pytest.raises(ValueError, match="not both"):
            SyntheticDrivingDataset(
                "random", length=2, baseline=0.5, ranges=RandomRanges(baseline=(0.3, 0.4))
            )
        with pytest.raises(ValueError, match="augment=None"):
            SyntheticDrivingDataset(outputs=("flow", "class_id"), augment=Augment(crop=(32, 32)))
        with pytest.raises(ValueError, match="clip"):
            SyntheticDrivingDataset(outputs=("flow", "objects"), clip=3)


class TestStep:
    """`step=k`: pairs (t, t + k) rendered directly, clips of frames k apart."""

    def test_paper_pairs_of_the_step(self):
        data = SyntheticDrivingDataset(sequences=["S4T1", "S2T3"], size=SIZE, supersample=1, step=3)
        assert len(data) == (10 - 3) + (20 - 3)
        assert data.locate(6) == ("S4T1", 6) and data.locate(7) == ("S2T3", 0)
        sample = data[6]
        assert sample["meta"]["step"] == 3 and sample["meta"]["frame"] == 6
        scene = data.scene("S4T1")
        pair = render_pair(scene, 6, step=3, outputs=("image1", "image2", "flow", "valid"), supersample=1)
        assert torch.equal(sample["flow"], pair["flow"].nan_to_num(nan=0.0))
        assert torch.equal(sample["valid"], pair["valid"])
        assert torch.equal(sample["image2"], pair["image2"])
        assert "step" not in SyntheticDrivingDataset(sequences="S4T1", size=SIZE, supersample=1)[0]["meta"]

    def test_step_one_is_the_default(self):
        default = SyntheticDrivingDataset(sequences="S4T1", size=SIZE, supersample=1)
        one = SyntheticDrivingDataset(sequences="S4T1", size=SIZE, supersample=1, step=1)
        assert len(default) == len(one)
        assert_samples_equal(default[4], one[4])

    def test_random_scenes_span_the_step(self):
        classic = RandomRanges.classic()
        data = SyntheticDrivingDataset(
            "random", length=4, seed=2, size=SIZE, supersample=1, step=4, ranges=classic
        )
        scene, frame, meta = data.pair_scene(1)
        assert scene.num_frames == frame + 5 and meta["step"] == 4
        pair = render_pair(scene, frame, step=4, outputs=("flow", "valid"), supersample=1)
        assert torch.equal(data[1]["flow"], pair["flow"].nan_to_num(nan=0.0))
        # the draws are those of step 1: the same scene, two more frames
        plain = SyntheticDrivingDataset("random", length=4, seed=2, size=SIZE, supersample=1, ranges=classic)
        assert plain.pair_scene(1)[0].camera == scene.camera

    def test_clips_of_frames_step_apart(self):
        data = SyntheticDrivingDataset(sequences="S4T1", size=SIZE, supersample=1, clip=3, step=2,
                                       outputs=("images", "flow", "valid", "world_T_camera"))  # fmt: skip
        assert len(data) == 10 - 5 + 1
        clip = data[1]
        scene = data.scene("S4T1")
        assert clip["images"].shape == (3, 3, *SIZE)
        assert torch.equal(clip["world_T_camera"], torch.stack([scene.camera_pose(f) for f in (1, 3, 5)]))
        for j, first in enumerate((1, 3)):
            pair = render_pair(scene, first, step=2, outputs=("image1", "flow", "valid"), supersample=1)
            assert torch.equal(clip["flow"][j], pair["flow"].nan_to_num(nan=0.0))
            assert torch.equal(clip["images"][j], pair["image1"])

    @pytest.mark.parametrize(
        ("options", "message"),
        [
            (dict(step=0), "step must be an int >= 1"),
            (dict(step=2.0), "step must be an int >= 1"),
            (
                dict(step=10),
                r"step 10 passes the last frame \(10 frames of sequences \['S4T1'\], .* choose step <= 9",
            ),
            (dict(step=5, clip=3), r"a sample spans 11\); choose step <= 4"),
        ],
    )
    def test_exceptions(self, options, message):
        with pytest.raises(ValueError, match=message):
            SyntheticDrivingDataset(sequences=["S4T1", "S1T2"], size=SIZE, **options)


def _lighting_repr(lighting) -> str:
    """repr(lighting) as it was before environment maps: its fields then, the map's own at their defaults."""
    assert (lighting.environment, lighting.environment_rotation_deg, lighting.environment_ambient) == (
        None, 0.0, False
    )  # fmt: skip
    fields = ("sun_direction", "sun", "ambient", "sky_horizon", "sky_zenith", "colour")
    return f"Lighting({', '.join(f'{name}={getattr(lighting, name)!r}' for name in fields)})"


def _random_fingerprint(scene, frame, meta) -> str:
    """A hash of everything a random scene is made of (poses, camera, light, factors, meshes)."""
    import hashlib

    parts = [
        repr(frame),
        repr(sorted(meta.items())),
        repr(scene.camera.trajectory),
        repr(scene.camera.intrinsics),
    ]
    parts += [repr(scene.camera.baseline), _lighting_repr(scene.lighting), repr(scene.factors)]
    parts.append(repr(scene.num_frames))
    parts.append(repr(sorted(scene.meta.items())))
    for obj in scene.objects:
        parts += [obj.name, repr(obj.object_id), repr(obj.trajectory)]
        for t in (obj.mesh.verts, obj.mesh.faces, obj.mesh.uv, obj.mesh.face_material):
            parts.append(hashlib.sha256(t.contiguous().numpy().tobytes()).hexdigest())
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


class TestRandomWorldAndFactors:
    # random_pair's scenes before the world and factor ranges existed (seed 0 classic ranges; seed 7
    # two vehicles and a drawn baseline), indices 0-5 at 32x24
    BEFORE = {
        0: ["ef6d687da0bccaf0", "84f408f61f08064c", "aa5796c8a67eaa33", "c663fb799473767c",
            "b30d6a46b623dab4", "be0ea74ff5411dcd"],
        7: ["8e67eaedaac5b58b", "c69b26f70f366bfd", "6526ba3d87312abb", "0dcd92da44a6a879",
            "c873aa99646bd1a8", "42441eed379c928c"],
    }  # fmt: skip

    def test_classic_ranges_keep_the_scenes_bit_identical(self):
        for seed, ranges in (
            (0, RandomRanges.classic()),
            (7, RandomRanges.classic(vehicles=(2, 2), baseline=(0.3, 0.6))),
        ):
            found = [_random_fingerprint(*random_pair(seed, i, ranges, (24, 32))) for i in range(6)]
            assert found == self.BEFORE[seed]

    WIDE = dict(
        vehicles=(6, 6), vehicle_scale=(0.7, 1.4), vehicle_colours=True, camera_height=(1.0, 3.0),
        fov_deg=(40.0, 90.0), sun_elevation_deg=(5.0, 60.0), sun_azimuth_deg=(-90.0, 90.0), fog=(0.0, 0.05),
        blur=(0.1, 0.5), noise=(0.0, 0.03), exposure=(-0.3, 0.3), dusk=(0.0, 1.0),
    )  # fmt: skip

    def test_new_ranges_are_drawn_per_pair_and_reproducible(self):
        ranges = RandomRanges.classic(**self.WIDE)
        scenes = [random_pair(3, i, ranges, (24, 32)) for i in range(6)]
        again = [random_pair(3, i, ranges, (24, 32)) for i in range(6)]
        assert [_random_fingerprint(*s) for s in scenes] == [_random_fingerprint(*s) for s in again]
        heights = {s.camera.trajectory.start[2] for s, _, _ in scenes}
        focals = {s.intrinsics.fx for s, _, _ in scenes}
        suns = {s.lighting.sun_direction for s, _, _ in scenes}
        assert len(heights) == len(focals) == len(suns) == 6
        assert all(1.0 <= h <= 3.0 for h in heights)
        for scene, _, meta in scenes:
            assert len(scene.objects) == 7 and len({o.object_id for o in scene.objects}) == 7
            assert set(meta["factors"]) == {"fog", "blur", "noise", "exposure", "dusk"}
            assert (
                scene.factors.motion_blur.shutter == meta["factors"]["blur"]
                and 0.1 <= meta["factors"]["blur"]
            )
            lengths = {
                round(float(o.mesh.verts[:, 0].max() - o.mesh.verts[:, 0].min()), 6)
                for o in scene.objects[1:]
            }
            assert len(lengths) > 1  # vehicle sizes drawn
        paints = {int(o.mesh.face_material.max()) for s, _, _ in scenes for o in s.objects[1:]}
        assert len(paints) == 2

    def test_factors_leave_the_world_as_drawn(self):
        """The factor ranges draw from uniforms of their own: the geometry, camera and light stay."""
        world = {k: v for k, v in self.WIDE.items() if k not in ("fog", "blur", "noise", "exposure", "dusk")}
        plain = random_pair(3, 2, RandomRanges.classic(**world), (24, 32))[0]
        fogged = random_pair(3, 2, RandomRanges.classic(**world, fog=(0.01, 0.02)), (24, 32))[0]
        assert fogged.factors.fog.on and not plain.factors.on
        assert repr(fogged.camera) == repr(plain.camera) and fogged.lighting == plain.lighting
        assert [repr(o.trajectory) for o in fogged.objects] == [repr(o.trajectory) for o in plain.objects]

    @pytest.mark.parametrize(
        ("field", "value"),
        [("vehicle_scale", (0.2, 1.0)), ("camera_height", (2.0, 1.0)), ("fov_deg", (5.0, 40.0)),
         ("sun_elevation_deg", (-5.0, 10.0)), ("fog", (-0.1, 0.0)), ("blur", (0.0, 2.0)),
         ("vehicle_colours", 1), ("vehicles", (0, 7))],
    )  # fmt: skip
    def test_bad_new_ranges_name_the_field(self, field, value):
        with pytest.raises(ValueError, match=f"RandomRanges.{field}"):
            RandomRanges(**{field: value})


class TestSupersampleMode:
    def test_full_mode_reaches_the_images_and_nothing_else(self):
        from torchflow.scene.presets import paper_sequence as sequence

        scene = sequence("complex-S4T4", size=(36, 48))
        outputs = ("flow", "valid", "image1", "image2")
        adaptive = SyntheticDrivingDataset(sequences="complex-S4T4", size=(36, 48), outputs=outputs)[0]
        full = SyntheticDrivingDataset(
            sequences="complex-S4T4", size=(36, 48), outputs=outputs, supersample_mode="full"
        )[0]
        expected = render_pair(scene, 0, outputs=outputs, supersample_mode="full")
        assert torch.equal(full["image1"], expected["image1"]) and torch.equal(
            full["image2"], expected["image2"]
        )
        assert not torch.equal(full["image1"], adaptive["image1"])
        assert torch.equal(full["flow"], adaptive["flow"]) and torch.equal(full["valid"], adaptive["valid"])
        with pytest.raises(ValueError, match="supersample_mode"):
            SyntheticDrivingDataset(supersample_mode="half")
