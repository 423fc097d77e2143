"""The stereo method registry: a stereo method is a callable (left, right) -> disparity with a name.

left, right: (3, H, W) float RGB in [0, 1], the rectified left and right images of one frame (the right
camera `baseline` metres along the left camera's x axis, `torchflow.render_pair`'s "image1" and
"image_right1"); disparity: (H, W) float32 in pixels on the left image's grid, x_left - x_right of the
point seen at each left pixel (fx · B / z). NaN, ±inf or a negative value means "no match": the metrics
score such a pixel as an outlier (`torchflow.evaluation.metrics`). A plain function, a
`torch.nn.Module` or any callable returning a tensor or a NumPy array of that shape can be registered:

    import torchflow.methods as methods
    methods.register_stereo_method("flat", lambda left, right: torch.full(left.shape[1:], 8.0))
    methods.get_stereo_method("flat")(left, right)

Built in: "sgbm" and "bm" (OpenCV, `torchflow.methods.opencv_stereo`; need the `eval` extra).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from torchflow.errors import UserError
from torchflow.methods.registry import NamedCallable, Registry

__all__ = [
    "StereoMethod",
    "available_stereo_methods",
    "get_stereo_method",
    "register_stereo_method",
    "unregister_stereo_method",
]


@dataclass(frozen=True)
class StereoMethod(NamedCallable):
    """A named stereo method (attributes: `torchflow.methods.registry.NamedCallable`; `fn` is
    (left, right) -> disparity, see the module docstring)."""

    def __call__(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """Disparity of the left image as (H, W) float32 on left's device (NaN or negative: no match)."""
        if left.dim() != 3 or left.shape != right.shape:
            raise UserError(
                f"stereo method {self.name!r}: left and right must be (C, H, W) of one shape, got "
                f"{tuple(left.shape)} and {tuple(right.shape)}"
            )
        disparity = self._result("stereo method", self.fn(left, right), "an (H, W) disparity")
        while disparity.dim() > 2 and disparity.shape[0] == 1:
            disparity = disparity[0]
        if tuple(disparity.shape) != tuple(left.shape[1:]):
            raise UserError(
                f"stereo method {self.name!r} returned disparity of shape {tuple(disparity.shape)}, "
                f"expected {tuple(left.shape[1:])}"
            )
        return disparity.to(dtype=torch.float32, device=left.device)


_STEREO_METHODS = Registry("stereo method", StereoMethod)


def register_stereo_method(
    name: str, fn: Callable | None = None, *, requires=(), description: str = "", overwrite: bool = False
):
    """Register `fn` under `name`; without `fn`, a decorator that registers the function it decorates.

    Args:
        name: registry name (letters, digits, "_", ".", "+", "-"; no commas).
        fn: callable (left, right) -> disparity.
        requires: modules `fn` needs (checked by `StereoMethod.missing` before an evaluation starts).
        description: one line.
        overwrite: replace an existing stereo method of that name instead of raising.

    Returns:
        The `StereoMethod` (or, without `fn`, the decorator, which returns the function unchanged).

    Example:
        >>> register_stereo_method("flat", lambda a, b: torch.ones(a.shape[1:]), overwrite=True).name
        'flat'
    """
    return _STEREO_METHODS.register(name, fn, requires=requires, description=description, overwrite=overwrite)


def unregister_stereo_method(name: str) -> None:
    """Remove a registered stereo method (UserError if there is none of that name)."""
    _STEREO_METHODS.unregister(name)


def available_stereo_methods() -> list[str]:
    """Names of the registered stereo methods, in registration order (built-ins first)."""
    return _STEREO_METHODS.names()


def get_stereo_method(name: str) -> StereoMethod:
    """The stereo method registered as `name`, or an attribute imported from `"package.module:attribute"`
    or `"path/to/file.py:attribute"` (found as `torchflow.methods.get_method` finds flow methods).

    An imported `StereoMethod` is returned as it is; any other callable is wrapped as one named `name`.

    Raises:
        UserError: no such stereo method (the message lists the registered names), or the import fails.
    """
    return _STEREO_METHODS.get(name)
