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

import importlib.util
from collections.abc import Callable
from dataclasses import dataclass

import torch

from torchflow.errors import UserError
from torchflow.methods.registry import _NAME, _load_attribute

_REGISTRY: dict[str, StereoMethod] = {}


@dataclass(frozen=True)
class StereoMethod:
    """A named stereo method.

    Attributes:
        name: registry name (letters, digits, "_", ".", "+", "-").
        fn: callable (left, right) -> disparity, see the module docstring.
        requires: modules that must be importable for `fn` to run (e.g. ("cv2",)).
        description: one line for listings and tables.
    """

    name: str
    fn: Callable
    requires: tuple[str, ...] = ()
    description: str = ""

    def missing(self) -> list[str]:
        """The modules of `requires` that cannot be imported here."""
        return [module for module in self.requires if importlib.util.find_spec(module) is None]

    def __call__(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """Disparity of the left image as (H, W) float32 on left's device (NaN or negative: no match)."""
        if left.dim() != 3 or left.shape != right.shape:
            raise UserError(
                f"stereo method {self.name!r}: left and right must be (C, H, W) of one shape, got "
                f"{tuple(left.shape)} and {tuple(right.shape)}"
            )
        result = self.fn(left, right)
        if result is None:
            raise UserError(f"stereo method {self.name!r} returned None, expected an (H, W) disparity")
        try:
            disparity = torch.as_tensor(result)
        except (TypeError, ValueError, RuntimeError):
            raise UserError(
                f"stereo method {self.name!r} returned {type(result).__name__}, expected an (H, W) "
                "disparity tensor"
            ) from None
        while disparity.dim() > 2 and disparity.shape[0] == 1:
            disparity = disparity[0]
        if tuple(disparity.shape) != tuple(left.shape[1:]):
            raise UserError(
                f"stereo method {self.name!r} returned disparity of shape {tuple(disparity.shape)}, "
                f"expected {tuple(left.shape[1:])}"
            )
        return disparity.to(dtype=torch.float32, device=left.device)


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
    if fn is None:

        def decorator(function: Callable) -> Callable:
            register_stereo_method(
                name, function, requires=requires, description=description, overwrite=overwrite
            )
            return function

        return decorator
    if not isinstance(name, str) or not _NAME.match(name):
        raise UserError(f"stereo method name must be letters, digits, '_', '.', '+' or '-', got {name!r}")
    if not callable(fn):
        raise UserError(f"stereo method {name!r}: fn must be callable, got {type(fn).__name__}")
    if name in _REGISTRY and not overwrite:
        raise UserError(f"stereo method {name!r} is already registered (pass overwrite=True to replace it)")
    method = StereoMethod(name, fn, tuple(requires), description)
    _REGISTRY[name] = method
    return method


def unregister_stereo_method(name: str) -> None:
    """Remove a registered stereo method (UserError if there is none of that name)."""
    if name not in _REGISTRY:
        raise UserError(f"no stereo method {name!r} is registered")
    del _REGISTRY[name]


def available_stereo_methods() -> list[str]:
    """Names of the registered stereo methods, in registration order (built-ins first)."""
    return list(_REGISTRY)


def get_stereo_method(name: str) -> StereoMethod:
    """The stereo method registered as `name`, or an attribute imported from `"package.module:attribute"`
    or `"path/to/file.py:attribute"` (found as `torchflow.methods.get_method` finds flow methods).

    An imported `StereoMethod` is returned as it is; any other callable is wrapped as one named `name`.

    Raises:
        UserError: no such stereo method (the message lists the registered names), or the import fails.
    """
    if name in _REGISTRY:
        return _REGISTRY[name]
    if isinstance(name, str) and ":" in name:
        fn = _load_attribute(name)
        if isinstance(fn, StereoMethod):
            return fn
        if not callable(fn):
            raise UserError(f"stereo method {name!r}: {name.rpartition(':')[2]!r} is not callable")
        return StereoMethod(name, fn)
    raise UserError(
        f"unknown stereo method {name!r}; registered: {', '.join(available_stereo_methods())} "
        "(or give package.module:function or path/to/file.py:function)"
    )
