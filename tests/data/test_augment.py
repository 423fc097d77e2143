"""Tests of torchflow.data.augment: zoom and crop through the camera, the exact flip, photometric jitter,
reproducibility, and their use through SyntheticDrivingDataset."""

from __future__ import annotations

import math

import pytest
import torch
from torch.utils.data import DataLoader

from tests.data.test_dataset import assert_samples_equal
from torchflow import render_pair
from torchflow.camera import Intrinsics
from torchflow.data.augment import Augment, augment_generator, crop_intrinsics, flip_sample
from torchflow.data.dataset import SyntheticDrivingDataset, worker_init
from torchflow.data.photometric import defocus, hue_matrix, jitter_images
from torchflow.evaluation.validate import backward_warp, nrmse
from torchflow.scene.random_scenes import RandomRanges

SIZE = (48, 64)
GEOMETRY = ("flow", "valid", "mask", "depth", "object_id")
ALL = ("image1", "image2", "flow", "valid", "mask", "depth", "object_id", "flow_backward", "valid_backward")


def random_dataset(augment=None, outputs=GEOMETRY, size=SIZE, supersample=1, **kwargs):
    return SyntheticDrivingDataset(
        "random", length=20, seed=3, size=size, supersample=supersample, outputs=outputs, augment=augment,
        **kwargs,
    )  # fmt: skip


class TestCropIntrinsics:
    def test_closed_form(self):
        k = Intrinsics(500.0, 400.0, 320.0, 240.0, 640, 480)
        out = crop_intrinsics(k, 2.0, (100, 50), (240, 320))
        assert out == Intrinsics(1000.0, 800.0, 540.0, 430.0, 320, 240)

    def test_projection_is_zoomed_then_shifted(self):
        k = Intrinsics(500.0, 400.0, 320.5, 240.25, 640, 480)
        points = torch.tensor([[0.3, -0.2, 4.0], [-1.0, 0.5, 9.0]], dtype=torch.float64)
        out = crop_intrinsics(k, 1.7, (12.0, 30.0), (100, 200))
        expected = 1.7 * k.project(points) - torch.tensor([12.0, 30.0], dtype=torch.float64)
        torch.testing.assert_close(out.project(points), expected, rtol=0, atol=1e-12)

    def test_exceptions(self):
        k = Intrinsics(500.0, 500.0, 320.0, 240.0, 640, 480)
        with pytest.raises(ValueError, match="zoom"):
            crop_intrinsics(k, 0.0, (0, 0), (10, 10))
        with pytest.raises(ValueError, match="offset"):
            crop_intrinsics(k, 1.0, (0, math.nan), (10, 10))
        with pytest.raises(ValueError, match="size"):
            crop_intrinsics(k, 1.0, (0, 0), (10, 0))


class TestZoomCrop:
    def test_pure_crop_is_a_crop_of_the_full_render(self):
        full = random_dataset()
        crop = random_dataset(Augment(crop=(24, 32)))
        offsets = set()
        for index in range(4):
            a, b = full[index], crop[index]
            ox, oy = b["meta"]["augment"]["crop_x"], b["meta"]["augment"]["crop_y"]
            offsets.add((ox, oy))
            assert 0 <= ox <= SIZE[1] - 32 and 0 <= oy <= SIZE[0] - 24
            window = (slice(oy, oy + 24), slice(ox, ox + 32))
            assert b["flow"].shape == (2, 24, 32)
            assert torch.equal(b["depth"], a["depth"][window])
            assert torch.equal(b["object_id"], a["object_id"][window])
            # Valid in the crop => valid in the full image; the only losses are points leaving the crop.
            cropped_valid = a["valid"][window]
            assert not (b["valid"] & ~cropped_valid).any()
            lost = cropped_valid & ~b["valid"]
            assert (b["mask"][lost] == 2).all()
            target = a["flow"][:, window[0], window[1]][:, lost]
            cols, rows = torch.meshgrid(torch.arange(32.0), torch.arange(24.0), indexing="xy")
            u = cols[lost] + 0.5 + target[0]
            v = rows[lost] + 0.5 + target[1]
            assert ((u < 0) | (u >= 32) | (v < 0) | (v >= 24)).all()
            both = b["valid"]
            assert both.float().mean() > 0.3
            torch.testing.assert_close(
                b["flow"][:, both], a["flow"][:, window[0], window[1]][:, both], rtol=0, atol=1e-5
            )
        assert len(offsets) > 1

    def test_zoom_two_doubles_the_flow_at_matching_points(self):
        # With s = 2 and the offset 0.5, the zoomed pixel centre (2i + 0.5, 2j + 0.5) is the full
        # camera's pixel centre (i + 0.5, j + 0.5): u' = 2u - 0.5. The same 3D point, the same motion,
        # projected through a camera twice the focal length: the flow doubles.
        scene, frame, _ = random_dataset(size=(24, 32)).pair_scene(2)
        full = render_pair(scene, frame, outputs=("flow", "valid"))
        camera = crop_intrinsics(scene.intrinsics, 2.0, (0.5, 0.5), (46, 62))
        zoomed = render_pair(scene.with_intrinsics(camera), frame, outputs=("flow", "valid"))
        flow2, valid2 = zoomed["flow"][:, ::2, ::2], zoomed["valid"][::2, ::2]
        flow1, valid1 = full["flow"][:, :23, :31], full["valid"][:23, :31]
        both = valid1 & valid2
        assert both.float().mean() > 0.8 and flow1[:, both].abs().max() > 0.5
        torch.testing.assert_close(flow2[:, both], 2 * flow1[:, both], rtol=1e-5, atol=1e-5)

    def test_dataset_zoom_renders_through_the_zoomed_camera(self):
        augment = Augment(crop=(32, 40), zoom=(1.0, 2.0))
        data = random_dataset(augment, outputs=("flow", "valid", "intrinsics"))
        zooms = []
        for index in (0, 5):
            sample = data[index]
            params = data.augment_params(index)
            zooms.append(params.zoom)
            assert sample["meta"]["augment"] == params.meta()
            scene, frame, _ = data.pair_scene(index)
            camera = crop_intrinsics(scene.intrinsics, params.zoom, params.offset, (32, 40))
            assert torch.equal(sample["intrinsics"], camera.K)
            assert (
                params.offset[0] <= params.zoom * SIZE[1] - 40
                and params.offset[1] <= params.zoom * SIZE[0] - 32
            )
            pair = render_pair(scene.with_intrinsics(camera), frame, outputs=("flow", "valid"))
            assert torch.equal(sample["valid"], pair["valid"])
            assert torch.equal(sample["flow"], pair["flow"].nan_to_num(0.0))
        assert all(1.0 <= z <= 2.0 for z in zooms) and zooms[0] != zooms[1]

    def test_paper_preset_with_zoom_out(self):
        data = SyntheticDrivingDataset(
            sequences=["complex-S2T3"],
            size=SIZE,
            supersample=1,
            augment=Augment(crop=(36, 48), zoom=(0.75, 1.2)),
        )
        sample = data[4]
        assert sample["image1"].shape == (3, 36, 48) and sample["flow"].shape == (2, 36, 48)
        assert (
            sample["meta"]["sequence"] == "complex-S2T3" and 0.75 <= sample["meta"]["augment"]["zoom"] <= 1.2
        )

    def test_crop_must_fit_in_the_zoomed_image(self):
        with pytest.raises(ValueError, match="Augment.zoom"):
            random_dataset(Augment(crop=(24, 40), zoom=(0.5, 1.0)))  # needs zoom >= 40 / 64
        with pytest.raises(ValueError, match="Augment.zoom"):
            random_dataset(Augment(zoom=(0.9, 1.0)))  # full-size output needs zoom >= 1
        random_dataset(Augment(crop=(24, 40), zoom=(0.625, 1.0)))  # exactly the minimum is fine


class TestFlip:
    def test_flip_is_the_exact_mirror(self):
        plain = random_dataset(outputs=ALL, supersample=2)
        flipped = random_dataset(Augment(flip=1.0), outputs=ALL, supersample=2)
        for index in (1, 4):
            a, b = plain[index], flipped[index]
            assert b["meta"]["augment"]["flip"] is True
            for key in ("image1", "image2", "valid", "mask", "depth", "object_id", "valid_backward"):
                assert torch.equal(b[key], a[key].flip(-1)), key
            for key in ("flow", "flow_backward"):
                assert torch.equal(b[key][0], -a[key][0].flip(-1)), key
                assert torch.equal(b[key][1], a[key][1].flip(-1)), key
                assert not torch.signbit(b[key][:, ~b["valid" if key == "flow" else "valid_backward"]]).any()
            warped, mask = backward_warp(b["image2"], b["flow"], b["valid"])
            error = nrmse(b["image1"], warped, mask)
            warped0, mask0 = backward_warp(a["image2"], a["flow"], a["valid"])
            assert error < 0.05 and error == pytest.approx(nrmse(a["image1"], warped0, mask0), rel=1e-9)

    def test_flip_probability_draws(self):
        data = SyntheticDrivingDataset("random", length=400, seed=1, augment=Augment(flip=0.5))
        flips = [data.augment_params(i).flip for i in range(400)]
        assert 150 < sum(flips) < 250
        never = SyntheticDrivingDataset("random", length=50, seed=1, augment=Augment(flip=0.0))
        assert not any(never.augment_params(i).flip for i in range(50))

    def test_flipped_poses_and_intrinsics_reproject_to_the_flipped_flow(self):
        static = RandomRanges.classic(vehicles=(0, 0))  # nothing moves but the camera
        outputs = ("flow", "valid", "depth", "intrinsics", "world_T_camera")
        size = (40, 56)
        for flip in (0.0, 1.0):
            data = random_dataset(Augment(crop=size, flip=flip), outputs=outputs, ranges=static)
            sample = data[6]
            assert sample["intrinsics"][0, 2] != size[1] / 2  # an off-centre crop: the mirror moves cx
            k, poses, depth, valid = (
                sample["intrinsics"],
                sample["world_T_camera"],
                sample["depth"],
                sample["valid"],
            )
            assert torch.linalg.det(poses[:, :3, :3]).sub(1).abs().max() < 1e-12
            camera1_T_camera0 = torch.linalg.solve(poses[1], poses[0])
            rows, cols = torch.meshgrid(torch.arange(size[0]), torch.arange(size[1]), indexing="ij")
            pixels = torch.stack((cols + 0.5, rows + 0.5, torch.ones(size))).to(torch.float64)[:, valid]
            points = torch.linalg.solve(k, pixels) * depth[valid].to(torch.float64)
            moved = camera1_T_camera0[:3, :3] @ points + camera1_T_camera0[:3, 3:]
            projected = k @ moved
            expected = projected[:2] / projected[2] - pixels[:2]
            assert valid.float().mean() > 0.3 and expected.abs().max() > 0.5
            torch.testing.assert_close(
                sample["flow"][:, valid].to(torch.float64), expected, rtol=0, atol=2e-3
            )

    def test_flip_sample_intrinsics_and_poses(self):
        k = Intrinsics(50.0, 50.0, 10.25, 12.0, 32, 24).K
        pose = torch.eye(4, dtype=torch.float64)
        pose[:3, 3] = torch.tensor([1.0, 2.0, 3.0])
        out = flip_sample({"intrinsics": k, "world_T_camera": pose.expand(2, 4, 4), "meta": {"frame": 3}}, 32)
        assert out["intrinsics"][0, 2] == 32 - 10.25 and torch.equal(out["intrinsics"][1:], k[1:])
        expected = torch.diag(torch.tensor([1.0, -1.0, 1.0, 1.0], dtype=torch.float64)) @ pose
        expected = expected @ torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=torch.float64))
        assert torch.equal(out["world_T_camera"][1], expected) and out["meta"] == {"frame": 3}

    def test_flip_sample_of_a_clip_flips_each_frame_and_pair(self):
        gen = torch.Generator().manual_seed(4)
        clip = {
            "images": torch.rand(4, 3, 5, 6, generator=gen),
            "flow": torch.randn(3, 2, 5, 6, generator=gen),
            "valid": torch.rand(3, 5, 6, generator=gen) > 0.5,
            "world_T_camera": torch.linalg.matrix_exp(
                torch.randn(4, 4, 4, generator=gen, dtype=torch.float64)
            ),
        }
        clip["flow"][:, :, 0] = 0.0
        out = flip_sample(clip, 6)
        for j in range(3):
            pair = {"image1": clip["images"][j], "flow": clip["flow"][j], "valid": clip["valid"][j],
                    "world_T_camera": clip["world_T_camera"][j : j + 2]}  # fmt: skip
            expected = flip_sample(pair, 6)
            assert torch.equal(out["images"][j], expected["image1"])
            assert torch.equal(out["flow"][j], expected["flow"])
            assert torch.equal(out["valid"][j], expected["valid"])
            assert torch.equal(out["world_T_camera"][j : j + 2], expected["world_T_camera"])
        assert not torch.signbit(out["flow"][:, 0, 0]).any()

    def test_flip_sample_exceptions(self):
        with pytest.raises(ValueError, match="normals"):
            flip_sample({"flow": torch.zeros(2, 4, 4), "normals": torch.zeros(3, 4, 4)}, 4)


class TestPhotometric:
    def test_ground_truth_untouched_images_changed(self):
        outputs = ("image1", "image2", "flow", "valid", "mask")
        augment = Augment(
            gain=(0.8, 1.2), brightness=(0.6, 1.4), contrast=(0.6, 1.4), saturation=(0.5, 1.5),
            hue_deg=(-30.0, 30.0), noise_sigma=(0.0, 0.02), defocus_sigma=(0.0, 1.5),
        )  # fmt: skip
        plain, jittered = random_dataset(outputs=outputs), random_dataset(augment, outputs=outputs)
        a, b = plain[3], jittered[3]
        for key in ("flow", "valid", "mask"):
            assert torch.equal(a[key], b[key]), key
        for key in ("image1", "image2"):
            assert b[key].dtype == torch.float32 and b[key].shape == a[key].shape
            assert 0 <= b[key].min() and b[key].max() <= 1
            assert (a[key] - b[key]).abs().mean() > 1e-3

    def test_closed_forms(self):
        image = torch.rand(3, 8, 10, generator=torch.Generator().manual_seed(1))
        other = image.flip(-1) * 0.5  # a second frame of another mean
        gen = augment_generator(0, 0)

        def jitter(**ranges):
            params = Augment(**ranges).draw(gen, (8, 10))
            return jitter_images(image, other, params, gen)

        bright, _ = jitter(brightness=(1.5, 1.5))
        assert torch.equal(bright, (image * 1.5).clamp(0, 1))
        gained, _ = jitter(gain=(0.5, 0.5))
        assert torch.equal(gained, image * 0.5)
        grey, _ = jitter(saturation=(0.0, 0.0))
        luma = 0.299 * image[0] + 0.587 * image[1] + 0.114 * image[2]
        torch.testing.assert_close(grey, luma.expand(3, -1, -1), rtol=0, atol=1e-6)
        rotated, _ = jitter(hue_deg=(120.0, 120.0))  # red -> green -> blue -> red
        torch.testing.assert_close(rotated, image[[2, 0, 1]], rtol=0, atol=1e-6)
        low1, low2 = jitter(contrast=(0.5, 0.5))
        mean = (1 + 0.5) / 2 * luma.mean()  # the pair's mean grey
        torch.testing.assert_close(low1, mean + 0.5 * (image - mean), rtol=0, atol=1e-6)
        torch.testing.assert_close(low2, mean + 0.5 * (other - mean), rtol=0, atol=1e-6)
        params = Augment(contrast=(0.5, 0.5), colour_per_frame=True).draw(gen, (8, 10))
        _, own2 = jitter_images(image, other, params, gen)
        own_mean = 0.5 * luma.mean()
        torch.testing.assert_close(own2, own_mean + 0.5 * (other - own_mean), rtol=0, atol=1e-6)
        same1, same2 = jitter()
        assert torch.equal(same1, image) and torch.equal(same2, other)

    @pytest.mark.parametrize("per_frame", [False, True])
    def test_one_affine_map_equals_the_steps(self, per_frame):
        gen = torch.Generator().manual_seed(3)
        images = [torch.rand(3, 9, 11, generator=gen, dtype=torch.float64) * s for s in (1.0, 0.6)]
        augment = Augment(
            gain=(0.7, 1.3), brightness=(0.6, 1.4), contrast=(0.5, 1.5), saturation=(0.3, 1.7),
            hue_deg=(-60.0, 60.0), colour_per_frame=per_frame,
        )  # fmt: skip
        params = augment.draw(augment_generator(0, 5), (9, 11))
        luma = torch.tensor([0.299, 0.587, 0.114], dtype=torch.float64)

        def grey(x):
            return torch.einsum("c,chw->hw", luma, x)

        steps = [x * torch.tensor(params.gain[k], dtype=torch.float64)[:, None, None] * params.brightness[k]
                 for k, x in enumerate(images)]  # fmt: skip
        means = [grey(x).mean() for x in steps]
        if not per_frame:
            means = [sum(means) / 2] * 2
        for k, x in enumerate(steps):
            x = means[k] + params.contrast[k] * (x - means[k])
            x = grey(x) + params.saturation[k] * (x - grey(x))
            x = torch.einsum("ij,jhw->ihw", hue_matrix(params.hue_deg[k]), x)
            steps[k] = x.clamp(0, 1)
        got = jitter_images(*images, params, augment_generator(0, 5))
        for k in (0, 1):
            torch.testing.assert_close(got[k], steps[k], rtol=0, atol=1e-12)
        assert not torch.allclose(got[0], images[0], atol=1e-2)

    def test_hue_matrix_is_a_rotation_keeping_grey(self):
        r = hue_matrix(37.0)
        torch.testing.assert_close(r @ r.T, torch.eye(3, dtype=torch.float64))
        torch.testing.assert_close(r @ torch.ones(3, dtype=torch.float64), torch.ones(3, dtype=torch.float64))
        torch.testing.assert_close(hue_matrix(37.0) @ hue_matrix(-37.0), torch.eye(3, dtype=torch.float64))

    def test_blur_equals_the_2d_convolution(self):
        image = torch.rand(3, 12, 15, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
        sigma, radius = 0.8, 3
        taps = torch.exp(-0.5 * (torch.arange(-radius, radius + 1, dtype=torch.float64) / sigma) ** 2)
        kernel = torch.outer(taps, taps) / taps.sum() ** 2
        padded = torch.nn.functional.pad(image[None], (radius,) * 4, mode="replicate")[0]
        expected = torch.zeros_like(image)
        for dy in range(2 * radius + 1):
            for dx in range(2 * radius + 1):
                expected += kernel[dy, dx] * padded[:, dy : dy + 12, dx : dx + 15]
        torch.testing.assert_close(defocus(image, sigma), expected, rtol=0, atol=1e-12)
        assert torch.equal(defocus(image, 0.0), image)

    def test_noise_level_and_independent_frames(self):
        image = torch.full((3, 64, 64), 0.5)
        params = Augment(noise_sigma=(0.02, 0.02)).draw(augment_generator(0, 1), (64, 64))
        noisy1, noisy2 = jitter_images(image, image, params, augment_generator(0, 1))
        d1, d2 = (noisy1 - 0.5).flatten().double(), (noisy2 - 0.5).flatten().double()
        assert d1.std() == pytest.approx(0.02, rel=0.05) and d2.std() == pytest.approx(0.02, rel=0.05)
        assert abs(torch.corrcoef(torch.stack((d1, d2)))[0, 1]) < 0.05

    def test_colour_shared_unless_per_frame(self):
        ranges = dict(gain=(0.5, 1.5), brightness=(0.5, 1.5), hue_deg=(-90.0, 90.0))
        shared = Augment(**ranges).draw(augment_generator(0, 9), SIZE)
        own = Augment(**ranges, colour_per_frame=True).draw(augment_generator(0, 9), SIZE)
        assert shared.gain[0] == shared.gain[1] and shared.hue_deg[0] == shared.hue_deg[1]
        assert own.gain[0] != own.gain[1] and own.hue_deg[0] != own.hue_deg[1]
        assert own.gain[0] == shared.gain[0]  # frame 1 draws the same numbers either way

    def test_draws_for_more_frames_extend_the_pair_draws(self):
        ranges = dict(
            zoom=(1.0, 2.0), flip=0.5, gain=(0.5, 1.5), hue_deg=(-90.0, 90.0), noise_sigma=(0.0, 0.1)
        )
        for per_frame in (False, True):
            augment = Augment(**ranges, colour_per_frame=per_frame)
            pair = augment.draw(augment_generator(0, 9), SIZE)
            assert augment.draw(augment_generator(0, 9), SIZE, frames=2) == pair
            clip = augment.draw(augment_generator(0, 9), SIZE, frames=5)
            assert len(clip.gain) == len(clip.brightness) == len(clip.hue_deg) == 5
            assert clip.gain[:2] == pair.gain and clip.hue_deg[:2] == pair.hue_deg
            assert (clip.zoom, clip.offset, clip.flip, clip.noise_sigma) == (
                pair.zoom, pair.offset, pair.flip, pair.noise_sigma
            )  # fmt: skip
            assert len(set(clip.gain)) == (5 if per_frame else 1)
        with pytest.raises(ValueError, match="frames"):
            Augment().draw(augment_generator(0, 0), SIZE, frames=1)


class TestReproducible:
    AUGMENT = Augment(
        crop=(32, 40), zoom=(1.0, 1.4), flip=0.5, brightness=(0.7, 1.3), noise_sigma=(0.0, 0.03)
    )

    def test_same_bytes_whatever_the_order_and_instance(self):
        outputs = ("image1", "image2", "flow", "valid")
        first, second = random_dataset(self.AUGMENT, outputs), random_dataset(self.AUGMENT, outputs)
        forward = [first[i] for i in (2, 3, 7)]
        backward = [second[i] for i in (7, 3, 2)][::-1]
        for a, b in zip(forward, backward, strict=True):
            assert_samples_equal(a, b)
        assert_samples_equal(first[-1], second[19])
        other = random_dataset(Augment(**{**self.AUGMENT.__dict__, "seed": 1}), outputs)
        assert other.augment_params(3) != first.augment_params(3)

    def test_dataloader_workers_and_batch_sizes(self):
        data = random_dataset(self.AUGMENT, ("image1", "flow", "valid"))
        indices = [0, 5, 9, 14]
        expected = [data[i] for i in indices]
        loader = DataLoader(data, batch_size=2, sampler=indices, num_workers=2, worker_init_fn=worker_init)
        batches = list(loader)
        (whole,) = list(DataLoader(data, batch_size=4, sampler=indices))
        for key in ("image1", "flow", "valid"):
            assert torch.equal(torch.cat([b[key] for b in batches]), torch.stack([s[key] for s in expected]))
            assert torch.equal(whole[key], torch.stack([s[key] for s in expected]))
        assert whole["meta"]["augment"]["flip"].tolist() == [s["meta"]["augment"]["flip"] for s in expected]

    def test_paper_preset_draws_depend_on_augment_seed_and_index(self):
        a = SyntheticDrivingDataset(size=SIZE, augment=Augment(crop=(24, 32), flip=0.5, seed=4))
        b = SyntheticDrivingDataset(
            sequences=["S1T1"], size=SIZE, augment=Augment(crop=(24, 32), flip=0.5, seed=4)
        )
        assert [a.augment_params(i) for i in range(10)] == [b.augment_params(i) for i in range(10)]
        assert len({a.augment_params(i).offset for i in range(10)}) > 1


class TestDevice:
    def test_augmented_sample_on_device(self, device):
        outputs = ("image1", "image2", "flow", "valid", "intrinsics", "world_T_camera")
        augment = Augment(crop=(24, 40), zoom=(1.0, 1.3), brightness=(0.8, 1.2), noise_sigma=(0.01, 0.01))
        plain = random_dataset(augment, outputs=outputs, device=device)[5]
        flipped = random_dataset(Augment(**{**augment.__dict__, "flip": 1.0}), outputs, device=device)[5]
        for sample in (plain, flipped):
            assert sample["image1"].device.type == device.type and sample["flow"].shape == (2, 24, 40)
            assert 0 <= sample["image2"].min() and sample["image2"].max() <= 1
        agree = (flipped["valid"] == plain["valid"].flip(-1)).float().mean()
        assert agree > 0.999
        both = flipped["valid"] & plain["valid"].flip(-1)
        mirrored = plain["flow"].flip(-1) * torch.tensor([-1.0, 1.0], device=device)[:, None, None]
        torch.testing.assert_close(flipped["flow"][:, both], mirrored[:, both], rtol=0, atol=1e-5)
        assert flipped["intrinsics"][0, 2] == 40 - plain["intrinsics"][0, 2]


class TestAugmentExceptions:
    @pytest.mark.parametrize(
        ("kwargs", "name"),
        [
            ({"crop": (0, 10)}, "Augment.crop"),
            ({"crop": [10, 10]}, "Augment.crop"),
            ({"zoom": (0.0, 1.0)}, "Augment.zoom"),
            ({"zoom": (2.0, 1.0)}, "Augment.zoom"),
            ({"flip": 1.5}, "Augment.flip"),
            ({"brightness": (-0.1, 1.0)}, "Augment.brightness"),
            ({"gain": (1.0,)}, "Augment.gain"),
            ({"hue_deg": (-200.0, 0.0)}, "Augment.hue_deg"),
            ({"noise_sigma": (0.0, math.inf)}, "Augment.noise_sigma"),
            ({"defocus_sigma": (-1.0, 1.0)}, "Augment.defocus_sigma"),
            ({"colour_per_frame": 1}, "Augment.colour_per_frame"),
            ({"seed": -1}, "Augment.seed"),
        ],
    )
    def test_bad_values_name_the_argument(self, kwargs, name):
        with pytest.raises(ValueError, match=name):
            Augment(**kwargs)

    def test_dataset_rejects_other_types(self):
        with pytest.raises(ValueError, match="augment"):
            random_dataset({"flip": 0.5})
        with pytest.raises(ValueError, match="sigma"):
            defocus(torch.zeros(3, 4, 4), -1.0)
