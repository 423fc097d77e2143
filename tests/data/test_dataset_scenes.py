"""Tests of SyntheticDrivingDataset's scene files and Scenes (`scenes=`), fixed factor strengths
(`factors=`), its size ceiling (`memory_limit=`), render_pair's names as sample keys (the old ones
deprecated) and the argument rules it shares (`torchflow.arguments`)."""

from __future__ import annotations

import pickle
import textwrap
import time
import warnings
from pathlib import Path

import pytest
import torch
from torch.utils.data import DataLoader

from tests.data.test_dataset import assert_samples_equal
from torchflow import render_pair
from torchflow.arguments import PAPER_SIZE
from torchflow.data.augment import Augment
from torchflow.data.dataset import SyntheticDrivingDataset, worker_init
from torchflow.data.samples import (
    DEFAULT_SAMPLE_OUTPUTS,
    PAIR_BYTES_PER_PIXEL,
    SAMPLE_OUTPUTS,
    check_outputs,
    sample_bytes_per_pixel,
)
from torchflow.errors import UserError
from torchflow.scene import load_scene, presets
from torchflow.scene.random_scenes import RandomRanges
from torchflow.truth import DEFAULT_OUTPUTS
from torchflow.truth.outputs import OUTPUTS

URBAN = Path(__file__).resolve().parents[2] / "scenes" / "urban.toml"
SIZE = (24, 32)
PAIR = ("image1", "image2", "flow", "valid", "depth", "intrinsics", "world_T_camera")
TINY = """
    [scene]
    name = "tiny"
    fps = 24.0
    num_frames = {frames}

    [camera]
    width = 40
    height = 30
    fx = 40.0
    fy = 40.0

    [camera.trajectory]
    type = "constant_velocity"
    start = [0.0, 0.0, 1.2]
    velocity = [2.0, 0.0, 0.0]

    [[objects]]
    name = "ground"
    id = 0
    kind = "grid"
    corner = [-5.0, -8.0, 0.0]
    edge_u = [30.0, 0.0, 0.0]
    edge_v = [0.0, 16.0, 0.0]
    nu = 6
    nv = 4
    material = "road"

    [[objects]]
    name = "box"
    id = 1
    kind = "box"
    center = [0.0, 0.0, 0.5]
    size = [1.0, 1.0, 1.0]
    material = "paint"

    [objects.trajectory]
    type = "constant_velocity"
    start = [6.0, 1.0, 0.0]
    velocity = [0.0, -3.0, 0.0]
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scenes") / "tiny.toml"
    path.write_text(textwrap.dedent(TINY.format(frames=5)))
    return path


def expected_sample(scene, frame, outputs=PAIR, **options) -> dict:
    """What a sample of (scene, frame) must hold: render_pair's outputs, 0 where NaN."""
    wanted = tuple(name for name in outputs if name in OUTPUTS) + ("valid",)
    pair = render_pair(scene, frame, outputs=wanted, supersample=1, **options)
    return {name: pair[name].nan_to_num(nan=0.0) if name == "flow" else pair[name] for name in outputs}


def assert_holds(sample: dict, expected: dict):
    for name, value in expected.items():
        assert torch.equal(sample[name], value), name


class TestSampleKeys:
    def test_accepted_names_are_the_table_and_what_render_pair_always_returns(self):
        assert SAMPLE_OUTPUTS == (*OUTPUTS, "intrinsics", "world_T_camera")
        assert check_outputs(("images", "flow"), clip=True) == ("image1", "image2", "flow")
        with pytest.raises(UserError, match="outputs has unknown names"):
            check_outputs(("images", "flow"))

    def test_default_sample_outputs_differ_from_render_pairs_on_purpose(self):
        assert DEFAULT_SAMPLE_OUTPUTS == ("image1", "image2", "flow", "valid")
        assert DEFAULT_OUTPUTS == ("flow", "mask", "valid")
        assert SyntheticDrivingDataset(size=SIZE).outputs == DEFAULT_SAMPLE_OUTPUTS
        import torchflow.data.dataset as dataset_module

        assert not hasattr(dataset_module, "DEFAULT_OUTPUTS")

    @pytest.mark.parametrize(("old", "new"), [("depth1", "depth"), ("object_id1", "object_id"),
                                              ("poses", "world_T_camera")])  # fmt: skip
    def test_old_names_warn_and_give_the_new_keys(self, old, new):
        with pytest.warns(
            DeprecationWarning, match=f"'{old}' is deprecated: give render_pair's name '{new}'"
        ):
            data = SyntheticDrivingDataset(sequences="S4T1", size=SIZE, supersample=1, outputs=("flow", old))
        current = SyntheticDrivingDataset(sequences="S4T1", size=SIZE, supersample=1, outputs=("flow", new))
        assert data.outputs == current.outputs == ("flow", new)
        assert_samples_equal(data[2], current[2])

    def test_new_names_do_not_warn(self):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            SyntheticDrivingDataset(size=SIZE, outputs=("flow", "depth", "object_id", "world_T_camera"))

    def test_every_table_output_reaches_the_sample(self):
        outputs = ("mask_backward", "face_id", "image1_linear", "flow_backward", "scene_flow_backward")
        data = SyntheticDrivingDataset(sequences="complex-S4T4", size=SIZE, supersample=1, outputs=outputs)
        sample = data[1]
        scene = presets.paper_sequence("complex-S4T4", size=(SIZE[0], SIZE[1]))
        pair = render_pair(scene, 1, outputs=(*outputs, "valid_backward"), supersample=1)
        for name in ("mask_backward", "face_id", "image1_linear"):
            assert torch.equal(sample[name], pair[name]), name
        for name in ("flow_backward", "scene_flow_backward"):
            assert torch.equal(sample[name], pair[name].nan_to_num(nan=0.0)), name
        assert bool((sample["scene_flow_backward"][:, ~pair["valid_backward"]] == 0).all())

    def test_augment_refuses_what_it_does_not_keep_exact(self):
        with pytest.raises(UserError, match=r"outputs \['image1_linear'\] are not augmented"):
            SyntheticDrivingDataset(size=SIZE, outputs=("flow", "image1_linear"), augment=Augment())
        options = dict(
            sequences="S4T1", size=SIZE, supersample=1, outputs=("flow", "mask_backward", "face_id")
        )
        flipped = SyntheticDrivingDataset(augment=Augment(flip=1.0), **options)[3]
        plain = SyntheticDrivingDataset(**options)[3]
        assert torch.equal(flipped["face_id"], plain["face_id"].flip(-1))
        assert torch.equal(flipped["mask_backward"], plain["mask_backward"].flip(-1))


class TestDefocus:
    def test_blur_sigma_is_the_deprecated_name_of_defocus_sigma(self):
        with pytest.warns(DeprecationWarning, match="defocus_sigma"):
            old = Augment(blur_sigma=(0.0, 1.0))
        assert old == Augment(defocus_sigma=(0.0, 1.0))
        with pytest.warns(DeprecationWarning, match="Augment.defocus_sigma"):
            assert old.blur_sigma == (0.0, 1.0)
        with pytest.raises(UserError, match="not both"):
            Augment(blur_sigma=(0.0, 1.0), defocus_sigma=(0.0, 1.0))


class TestArguments:
    @pytest.mark.parametrize(
        ("options", "message"),
        [
            (dict(outputs=()), "outputs is empty"),
            (dict(outputs="flow"), "outputs must be a sequence of names"),
            (dict(outputs=("flw",)), "did you mean 'flow'"),
            (dict(sequences=[]), "sequences is empty"),
            (dict(sequences=["S1T1", "S1T1"]), "sequences must be distinct"),
            (dict(scenes=[]), "scenes is empty"),
            (dict(scenes=[42]), r"scenes\[0\] must be the path of a scene file or a Scene"),
            (dict(factors={}), "factors is empty"),
            (dict(factors={"fogg": 0.1}), "did you mean 'fog'"),
            (dict(factors=[("fog", 0.1)]), "factors must be a dict"),
            (dict(factors={"fog": 5.0}), r"fog must be a number in \[0.0, 1.0\]"),
            (dict(supersample=3), "supersample must be one of 1, 2, 4"),
            (dict(size=(0, 10)), "size must be"),
            (dict(device="nowhere"), "device must be"),
            (dict(preset="random", length=2, seed=-1), r"seed must be an int in \[0, 2\*\*31\)"),
            (dict(preset="random", length=2, seed=1, scenes=["x.toml"]), "leave preset at its default"),
            (dict(preset="scenes"), "preset='scenes' needs scenes"),
            (dict(preset="kitti"), "preset must be one of"),
            (dict(scenes=["x.toml"], sequences=["S1T1"]), "sequences applies only to preset='paper'"),
        ],
    )
    def test_bad_arguments_name_the_argument(self, options, message):
        with pytest.raises(UserError, match=message):
            SyntheticDrivingDataset(**options)

    def test_defaults_are_the_named_ones(self):
        import inspect

        from torchflow.arguments import DEFAULT_SUPERSAMPLE

        parameters = inspect.signature(SyntheticDrivingDataset).parameters
        assert parameters["supersample"].default == DEFAULT_SUPERSAMPLE
        assert parameters["outputs"].default == DEFAULT_SAMPLE_OUTPUTS
        assert SyntheticDrivingDataset().scene("S1T1").intrinsics.size == PAPER_SIZE


class TestSizeCeiling:
    def test_a_size_that_cannot_fit_is_refused_at_once(self):
        start = time.perf_counter()
        with pytest.raises(
            UserError, match=r"^size 20000x20000 \(H x W\) needs about \d+\.\d GiB of working"
        ):
            SyntheticDrivingDataset(size=(20000, 20000))
        assert time.perf_counter() - start < 1.0

    def test_memory_limit_overrides_without_rendering(self, monkeypatch):
        import torchflow.data.samples as samples

        def no_render(*args, **kwargs):
            raise AssertionError("rendered")

        monkeypatch.setattr(samples, "render_pair", no_render)
        start = time.perf_counter()
        data = SyntheticDrivingDataset(size=(20000, 20000), memory_limit=2**50)
        assert len(data) == 460 and time.perf_counter() - start < 1.0
        with pytest.raises(UserError, match="size 480x640 .* needs about 0.1 GiB"):
            SyntheticDrivingDataset(memory_limit=2**20)
        with pytest.raises(UserError, match="memory_limit must be"):
            SyntheticDrivingDataset(memory_limit=-1)

    def test_the_estimate_scales_with_full_supersampling_and_renders_the_crop(self):
        assert sample_bytes_per_pixel(2, "adaptive") == sample_bytes_per_pixel(4, "adaptive") == 208
        assert sample_bytes_per_pixel(2, "full") == 4 * PAIR_BYTES_PER_PIXEL
        needed = 480 * 640 * 4 * PAIR_BYTES_PER_PIXEL
        SyntheticDrivingDataset(supersample_mode="full", memory_limit=needed + 1)
        with pytest.raises(UserError, match="size 480x640"):
            SyntheticDrivingDataset(supersample_mode="full", memory_limit=needed - 1)
        # an augmented sample renders its crop only
        SyntheticDrivingDataset(size=(20000, 20000), augment=Augment(crop=(48, 64)))
        with pytest.raises(UserError, match=r"the crop of Augment \(for size 480x640\) 400x600"):
            SyntheticDrivingDataset(augment=Augment(crop=(400, 600)), memory_limit=2**20)


class TestScenes:
    def test_pairs_are_render_pair_on_the_loaded_scene(self, tiny):
        data = SyntheticDrivingDataset(scenes=[tiny], outputs=PAIR, supersample=1)
        assert data.preset == "scenes" and len(data) == 4 and data.scenes == (str(tiny),)
        explicit = SyntheticDrivingDataset("scenes", scenes=[tiny], outputs=PAIR, supersample=1)
        assert explicit.preset == "scenes" and len(explicit) == 4
        scene = load_scene(tiny)
        for index in (0, 3):
            sample = data[index]
            assert sample["meta"] == {"sequence": "tiny", "scene": 0, "frame": index}
            assert sample["flow"].shape == (2, 30, 40)
            assert_holds(sample, expected_sample(scene, index))

    def test_urban_file_at_a_size_is_the_scene_rescaled(self):
        data = SyntheticDrivingDataset(scenes=str(URBAN), size=SIZE, outputs=PAIR, supersample=1)
        assert len(data) == 9 and data.locate(8) == (0, 8)
        loaded = load_scene(URBAN)
        scene = loaded.with_intrinsics(loaded.intrinsics.scaled(SIZE))
        assert_holds(data[5], expected_sample(scene, 5))

    def test_scenes_in_order_paths_and_objects(self, tiny):
        scene = load_scene(tiny)
        data = SyntheticDrivingDataset(scenes=[tiny, scene.with_baseline(0.2)], outputs=PAIR, supersample=1)
        assert len(data) == 8 and data.locate(4) == (1, 0) and data.locate(-1) == (1, 3)
        assert data[5]["meta"] == {"sequence": "tiny", "scene": 1, "frame": 1, "baseline": 0.2}
        assert_samples_equal(data[1], data[5] | {"meta": data[1]["meta"]})  # a baseline moves no pixel

    def test_pickling_keeps_paths_and_scenes_as_given(self, tiny):
        data = SyntheticDrivingDataset(scenes=[tiny], supersample=1)
        data[0]
        blob = pickle.dumps(data)
        assert len(blob) < 10_000  # the path, not the loaded scene
        assert_samples_equal(pickle.loads(blob)[2], data[2])
        given = SyntheticDrivingDataset(scenes=[load_scene(tiny)], supersample=1)
        assert_samples_equal(pickle.loads(pickle.dumps(given))[2], data[2])
        loader = DataLoader(data, batch_size=2, sampler=[3, 1], num_workers=1, worker_init_fn=worker_init)
        (batch,) = list(loader)
        assert torch.equal(batch["flow"], torch.stack([data[3]["flow"], data[1]["flow"]]))

    def test_clips_step_and_augment(self, tiny):
        clips = SyntheticDrivingDataset(scenes=[tiny], clip=3, supersample=1, outputs=("images", "flow"))
        assert len(clips) == 3
        pairs = SyntheticDrivingDataset(scenes=[tiny], supersample=1)
        assert torch.equal(clips[1]["flow"][1], pairs[2]["flow"])
        stepped = SyntheticDrivingDataset(scenes=[tiny], step=2, supersample=1, outputs=("flow",))
        assert len(stepped) == 3 and stepped[0]["meta"]["step"] == 2
        assert_holds(stepped[0], expected_sample(load_scene(tiny), 0, outputs=("flow",), step=2))
        augment = Augment(crop=(20, 24), zoom=(1.0, 1.5), flip=0.5, seed=1)
        augmented = SyntheticDrivingDataset(scenes=[tiny], augment=augment, supersample=1)
        sample = augmented[2]
        assert (
            sample["flow"].shape == (2, 20, 24)
            and sample["meta"]["augment"] == augmented.augment_params(2).meta()
        )

    def test_exceptions(self, tiny, tmp_path):
        with pytest.raises(FileNotFoundError):
            SyntheticDrivingDataset(scenes=[tmp_path / "missing.toml"])
        with pytest.raises(UserError, match=r"clip 6 is longer than scenes\[0\] 'tiny' \(the shortest has 5"):
            SyntheticDrivingDataset(scenes=[tiny], clip=6)
        with pytest.raises(UserError, match=r"step 5 passes the last frame \(5 frames of scenes\[0\] 'tiny'"):
            SyntheticDrivingDataset(scenes=[tiny], step=5)
        with pytest.raises(UserError, match="or scenes with a stereo camera"):
            SyntheticDrivingDataset(scenes=[tiny], outputs=("disparity",))
        SyntheticDrivingDataset(scenes=[tiny], outputs=("disparity",), baseline=0.3)
        with pytest.raises(UserError, match=r"the camera size of scenes\[0\] 30x40"):
            SyntheticDrivingDataset(scenes=[tiny], memory_limit=1000)
        with pytest.raises(UserError, match="Augment.zoom"):
            SyntheticDrivingDataset(scenes=[tiny], augment=Augment(crop=(31, 40)))


class TestFactors:
    def test_fog_changes_the_images_and_not_the_ground_truth(self, tiny):
        outputs = ("image1", "flow", "valid", "depth")
        for options in (dict(sequences="S4T4", size=SIZE), dict(scenes=[tiny])):
            plain = SyntheticDrivingDataset(outputs=outputs, supersample=1, **options)[1]
            foggy_data = SyntheticDrivingDataset(
                outputs=outputs, supersample=1, factors={"fog": 0.3}, **options
            )
            foggy = foggy_data[1]
            for name in ("flow", "valid", "depth"):
                assert torch.equal(foggy[name], plain[name]), name
            assert not torch.equal(foggy["image1"], plain["image1"])
            assert foggy["meta"]["factors"] == {"fog": 0.3} and "factors" not in plain["meta"]

    def test_paper_factors_are_paper_sequence_strengths(self):
        data = SyntheticDrivingDataset(sequences="S4T4", size=SIZE, factors={"fog": 0.02, "blur": 0.5},
                                       outputs=("image1", "image2"))  # fmt: skip
        scene = presets.paper_sequence("S4T4", size=(SIZE[0], SIZE[1]), fog=0.02, blur=0.5)
        pair = render_pair(scene, 2, outputs=("image1", "image2"))
        assert_holds(data[2], {"image1": pair["image1"], "image2": pair["image2"]})

    def test_random_factors_fix_what_the_ranges_draw(self):
        ranges = RandomRanges.classic(fog=(0.0, 0.05), noise=(0.0, 0.02))
        drawn = SyntheticDrivingDataset("random", length=4, seed=1, size=SIZE, ranges=ranges)
        fixed = SyntheticDrivingDataset("random", length=4, seed=1, size=SIZE, ranges=ranges,
                                        factors={"fog": 0.1})  # fmt: skip
        for index in range(4):
            (scene, _, meta), (base, _, base_meta) = fixed.pair_scene(index), drawn.pair_scene(index)
            assert scene.factors.fog.density == 0.1 and meta["factors"]["fog"] == 0.1
            assert meta["factors"]["noise"] == base_meta["factors"]["noise"]  # the other draws stay
            assert scene.factors.sensor == base.factors.sensor and scene.camera == base.camera
