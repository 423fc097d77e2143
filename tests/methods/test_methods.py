"""torchflow.methods: the registry, the OpenCV wrappers and the pure-torch Horn-Schunck."""

from __future__ import annotations

import math

import pytest
import torch

import torchflow.methods as methods
from torchflow.methods import get_method, horn_schunck, register_method, unregister_method
from torchflow.methods.horn_schunck import warp

SHIFT = (0.6, -0.4)  # (u, v): frame 2 is frame 1 moved right by 0.6 px and up by 0.4 px
BUILT_IN = ("tvl1", "dis", "farneback", "horn-schunck")


def smooth_image(
    height: int, width: int, shift=(0.0, 0.0), dtype=torch.float32, device="cpu"
) -> torch.Tensor:
    """(3, H, W) in ~[0.1, 0.9]: five fixed plane waves per channel (wavelengths 8-24 px), evaluated
    analytically at (x - u, y - v), so frame 2 = frame 1 translated by `shift` with no interpolation."""
    y, x = torch.meshgrid(
        torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64), indexing="ij"
    )
    x, y = x - shift[0], y - shift[1]
    generator = torch.Generator().manual_seed(3)
    channels = []
    for _ in range(3):
        value = torch.full_like(x, 0.5)
        for _ in range(5):
            angle, wavelength, phase = torch.rand(3, generator=generator, dtype=torch.float64).tolist()
            k = 2 * math.pi / (8 + 16 * wavelength)
            angle *= math.pi
            value = value + 0.08 * torch.sin(
                k * math.cos(angle) * x + k * math.sin(angle) * y + 2 * math.pi * phase
            )
        channels.append(value)
    return torch.stack(channels).to(dtype=dtype, device=device)


def translation_epe(flow: torch.Tensor) -> float:
    truth = torch.tensor(SHIFT, dtype=flow.dtype, device=flow.device).view(2, 1, 1)
    return float((flow - truth).pow(2).sum(0).sqrt().mean())


def needs_cv2(name: str) -> None:
    if get_method(name).requires:
        pytest.importorskip("cv2")


class TestRegistry:
    def test_built_ins_listed(self):
        assert set(BUILT_IN) <= set(methods.available_methods())

    def test_register_function_and_module(self):
        image = torch.rand(3, 6, 8)

        class Constant(torch.nn.Module):
            def forward(self, image1, image2):
                return torch.ones(
                    1, 2, *image1.shape[1:], dtype=torch.float64
                )  # batched, float64: normalised

        try:
            register_method("test-zero", lambda a, b: torch.zeros(2, *a.shape[1:]).numpy())
            register_method("test-module", Constant())
            assert {"test-zero", "test-module"} <= set(methods.available_methods())
            zero = get_method("test-zero")(image, image)
            assert zero.dtype == torch.float32 and zero.shape == (2, 6, 8) and not zero.any()
            assert get_method("test-module")(image, image).shape == (2, 6, 8)
            with pytest.raises(ValueError, match="already registered"):
                register_method("test-zero", lambda a, b: None)
        finally:
            unregister_method("test-zero")
            unregister_method("test-module")
        assert "test-zero" not in methods.available_methods()

    def test_decorator(self):
        @register_method("test-decorated")
        def decorated(image1, image2):
            return torch.zeros(2, *image1.shape[1:])

        try:
            assert get_method("test-decorated").fn is decorated
        finally:
            unregister_method("test-decorated")

    def test_import_path(self):
        method = get_method("torchflow.methods.horn_schunck:horn_schunck")
        assert method.fn is horn_schunck

    def test_file_path(self, tmp_path):
        script = tmp_path / "my_method.py"
        script.write_text(
            "import dataclasses\nimport torch\n"
            "from torchflow.methods import Method\n"
            "def ones(a, b):\n    return torch.ones(2, *a.shape[1:])\n"
            "named = Method('my-ones', ones, description='ones')\n"
            "not_callable = 3\n"
            "@dataclasses.dataclass\nclass Settings:\n    x: 'int' = 1\n"  # needs the module in sys.modules
        )
        image = torch.rand(3, 5, 7)
        wrapped = get_method(f"{script}:ones")
        assert wrapped.name == f"{script}:ones" and torch.equal(wrapped(image, image), torch.ones(2, 5, 7))
        named = get_method(f"{script}:named")  # a Method is returned as it is, with its own name
        assert named.name == "my-ones" and named.description == "ones"
        assert get_method(f"{script}:named") is named  # the file is imported once, like a module
        assert "my-ones" not in methods.available_methods()
        with pytest.raises(ValueError, match="not callable"):
            get_method(f"{script}:not_callable")
        with pytest.raises(ValueError, match="cannot import 'missing'"):
            get_method(f"{script}:missing")
        with pytest.raises(ValueError, match="no such file"):
            get_method(f"{tmp_path / 'absent.py'}:ones")

    def test_errors(self):
        with pytest.raises(ValueError, match="unknown method 'nope'; registered: tvl1"):
            get_method("nope")
        with pytest.raises(ValueError, match="name"):
            register_method("a,b", lambda a, b: None)
        with pytest.raises(ValueError, match="cannot import"):
            get_method("torchflow.nowhere:fn")
        wrong = methods.Method("wrong", lambda a, b: torch.zeros(2, 3, 3))
        with pytest.raises(ValueError, match="returned flow of shape"):
            wrong(torch.rand(3, 4, 4), torch.rand(3, 4, 4))
        with pytest.raises(ValueError, match="'none' returned None"):
            methods.Method("none", lambda a, b: None)(torch.rand(3, 4, 4), torch.rand(3, 4, 4))
        with pytest.raises(ValueError, match="'text' returned str"):
            methods.Method("text", lambda a, b: "flow")(torch.rand(3, 4, 4), torch.rand(3, 4, 4))


class TestBuiltIns:
    @pytest.mark.parametrize("name", BUILT_IN)
    def test_tiny_pair(self, name):
        needs_cv2(name)
        image1, image2 = torch.rand(3, 12, 16), torch.rand(3, 12, 16)
        flow = get_method(name)(image1, image2)
        assert flow.shape == (2, 12, 16) and flow.dtype == torch.float32
        assert torch.isfinite(flow).all()

    @pytest.mark.parametrize("name", BUILT_IN)
    def test_subpixel_translation(self, name):
        needs_cv2(name)
        flow = get_method(name)(smooth_image(48, 64), smooth_image(48, 64, SHIFT))
        assert translation_epe(flow) < 0.1


class TestHornSchunck:
    def test_batched_matches_single(self):
        image1 = torch.stack([smooth_image(24, 32), smooth_image(24, 32, (0.3, 0.2))])
        image2 = torch.stack([smooth_image(24, 32, SHIFT), smooth_image(24, 32, (0.0, 0.5))])
        batched = horn_schunck(image1, image2, iterations=10)
        assert batched.shape == (2, 2, 24, 32)
        torch.testing.assert_close(
            batched[1], horn_schunck(image1[1], image2[1], iterations=10), atol=1e-4, rtol=0
        )

    def test_device_and_dtype(self, device, dtype):
        flow = horn_schunck(
            smooth_image(24, 32, dtype=dtype, device=device),
            smooth_image(24, 32, SHIFT, dtype=dtype, device=device),
            iterations=20,
            warps=2,
        )
        assert flow.device.type == device.type and flow.dtype == dtype
        assert translation_epe(flow) < 0.15  # the 24 × 32 image has fewer interior pixels

    def test_gradient_reaches_image2(self):
        image1 = smooth_image(16, 20, dtype=torch.float64)
        image2 = smooth_image(16, 20, SHIFT, dtype=torch.float64).requires_grad_(True)
        flow = horn_schunck(image1, image2, iterations=5, warps=2, max_levels=2)
        flow.pow(2).sum().backward()
        assert image2.grad is not None and torch.isfinite(image2.grad).all() and image2.grad.abs().sum() > 0

    def test_gradcheck(self):
        image1 = torch.rand(1, 5, 6, dtype=torch.float64)
        image2 = torch.rand(1, 5, 6, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(
            lambda b: horn_schunck(image1, b, iterations=2, warps=1, max_levels=1, sigma=0), (image2,)
        )

    def test_warp_identity_and_shift(self):
        image = smooth_image(10, 12)[None]
        warped, inside = warp(image, torch.zeros(1, 2, 10, 12))
        torch.testing.assert_close(warped, image, atol=1e-5, rtol=0)
        assert inside.all()
        warped, inside = warp(image, torch.ones(1, 2, 10, 12))
        torch.testing.assert_close(warped[..., :-1, :-1], image[..., 1:, 1:], atol=1e-5, rtol=0)
        assert not inside[..., -1, :].any() and inside[..., :-1, :-1].all()

    def test_errors(self):
        with pytest.raises(ValueError, match="one shape"):
            horn_schunck(torch.rand(3, 8, 8), torch.rand(3, 8, 9))
        with pytest.raises(ValueError, match="scale"):
            horn_schunck(torch.rand(3, 8, 8), torch.rand(3, 8, 8), scale=1.5)
