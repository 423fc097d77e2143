"""The method registry: a flow method is a callable (image1, image2) -> flow with a name.

image1, image2: (3, H, W) float RGB in [0, 1] (frames t and t + 1); flow: (2, H, W) float32 forward flow
in pixels, channel 0 = u (right), 1 = v (down). A plain function, a `torch.nn.Module` or any callable
returning a tensor or a NumPy array of that shape can be registered.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import os
import re
import sys
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from torchflow.errors import UserError

__all__ = [
    "Method",
    "NamedCallable",
    "Registry",
    "available_methods",
    "get_method",
    "register_method",
    "unregister_method",
]

_NAME = re.compile(r"^[A-Za-z0-9_.+-]+$")  # no commas or spaces: the CLI takes comma-separated names


@dataclass(frozen=True)
class NamedCallable:
    """A named callable of a registry (a flow `Method`, a `StereoMethod`).

    Attributes:
        name: registry name (letters, digits, "_", ".", "+", "-").
        fn: the callable; its inputs and output are the kind's (see its module docstring).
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

    def _result(self, kind: str, result, expected: str) -> torch.Tensor:
        """`result` of `fn` as a tensor, or a UserError naming the method and what was `expected`."""
        if result is None:
            raise UserError(f"{kind} {self.name!r} returned None, expected {expected}")
        try:
            return torch.as_tensor(result)
        except (TypeError, ValueError, RuntimeError):
            raise UserError(
                f"{kind} {self.name!r} returned {type(result).__name__}, expected {expected} tensor"
            ) from None


@dataclass(frozen=True)
class Method(NamedCallable):
    """A named flow method (attributes: `NamedCallable`)."""

    def __call__(self, image1: torch.Tensor, image2: torch.Tensor) -> torch.Tensor:
        """Flow from image1 to image2 as (2, H, W) float32 on image1's device."""
        if image1.dim() != 3 or image1.shape != image2.shape:
            raise UserError(
                f"method {self.name!r}: image1 and image2 must be (C, H, W) of one shape, got "
                f"{tuple(image1.shape)} and {tuple(image2.shape)}"
            )
        flow = self._result("method", self.fn(image1, image2), "a (2, H, W) flow")
        if flow.dim() == 4 and flow.shape[0] == 1:
            flow = flow[0]
        expected = (2, *image1.shape[1:])
        if tuple(flow.shape) != expected:
            raise UserError(
                f"method {self.name!r} returned flow of shape {tuple(flow.shape)}, expected {expected}"
            )
        return flow.to(dtype=torch.float32, device=image1.device)


class Registry:
    """Named callables of one kind ("method", "stereo method"), each wrapped in `make` (a subclass of
    `NamedCallable`); names are also "package.module:attribute" or "path/to/file.py:attribute"."""

    def __init__(self, kind: str, make: type):
        self.kind, self.make = kind, make
        self._entries: dict[str, NamedCallable] = {}

    def register(self, name: str, fn=None, *, requires=(), description: str = "", overwrite: bool = False):
        """`register_method` for this registry's kind."""
        if fn is None:

            def decorator(function: Callable) -> Callable:
                self.register(name, function, requires=requires, description=description, overwrite=overwrite)
                return function

            return decorator
        kind = self.kind
        if not isinstance(name, str) or not _NAME.match(name):
            raise UserError(f"{kind} name must be letters, digits, '_', '.', '+' or '-', got {name!r}")
        if not callable(fn):
            raise UserError(f"{kind} {name!r}: fn must be callable, got {type(fn).__name__}")
        if name in self._entries and not overwrite:
            raise UserError(f"{kind} {name!r} is already registered (pass overwrite=True to replace it)")
        entry = self.make(name, fn, tuple(requires), description)
        self._entries[name] = entry
        return entry

    def unregister(self, name: str) -> None:
        if name not in self._entries:
            raise UserError(f"no {self.kind} {name!r} is registered")
        del self._entries[name]

    def names(self) -> list[str]:
        return list(self._entries)

    def get(self, name: str) -> NamedCallable:
        """`get_method` for this registry's kind."""
        if name in self._entries:
            return self._entries[name]
        if isinstance(name, str) and ":" in name:
            fn = _load_attribute(name)
            if isinstance(fn, self.make):
                return fn
            if not callable(fn):
                raise UserError(f"{self.kind} {name!r}: {name.rpartition(':')[2]!r} is not callable")
            return self.make(name, fn)
        raise UserError(
            f"unknown {self.kind} {name!r}; registered: {', '.join(self.names())} "
            "(or give package.module:function or path/to/file.py:function)"
        )


_METHODS = Registry("method", Method)


def register_method(
    name: str, fn: Callable | None = None, *, requires=(), description: str = "", overwrite: bool = False
):
    """Register `fn` under `name`; without `fn`, a decorator that registers the function it decorates.

    Args:
        name: registry name (letters, digits, "_", ".", "+", "-"; no commas).
        fn: callable (image1, image2) -> flow, e.g. a function or a `torch.nn.Module`.
        requires: modules `fn` needs (checked by `Method.missing` before a long evaluation starts).
        description: one line.
        overwrite: replace an existing method of that name instead of raising ValueError.

    Returns:
        The `Method` (or, without `fn`, the decorator, which returns the function unchanged).

    Example:
        >>> register_method("zero", lambda a, b: torch.zeros(2, *a.shape[1:]), overwrite=True).name
        'zero'
    """
    return _METHODS.register(name, fn, requires=requires, description=description, overwrite=overwrite)


def unregister_method(name: str) -> None:
    """Remove a registered method (ValueError if there is none of that name)."""
    _METHODS.unregister(name)


def available_methods() -> list[str]:
    """Names of the registered methods, in registration order (built-ins first)."""
    return _METHODS.names()


@contextlib.contextmanager
def _working_folder_on_path():
    """The current working directory first on sys.path for the duration, as `python -m` puts it there."""
    folder = os.getcwd()
    if folder in sys.path:
        yield
        return
    sys.path.insert(0, folder)
    importlib.invalidate_caches()  # a module written since the last import must be seen
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            sys.path.remove(folder)


def _load_attribute(name: str):
    """The object named by "package.module:attribute" (looked up from the current working directory first,
    then sys.path, as `python -m` does) or "path/to/file.py:attribute"."""
    source, _, attribute = name.rpartition(":")
    try:
        if source.endswith(".py"):
            path = Path(source)
            if not path.is_file():
                raise ImportError(f"no such file {source!r}")
            # registered under a name of its own, as dataclasses and pickle look a module up by name
            module_name = f"_torchflow_method_file_{path.stem}_{zlib.crc32(str(path.resolve()).encode()):08x}"
            module = sys.modules.get(module_name)
            if module is None:
                spec = importlib.util.spec_from_file_location(module_name, path)
                module = importlib.util.module_from_spec(spec)
                sys.modules[module_name] = module
                try:
                    spec.loader.exec_module(module)
                except BaseException:
                    del sys.modules[module_name]
                    raise
        else:
            with _working_folder_on_path():
                module = importlib.import_module(source)
        return getattr(module, attribute)
    except (ImportError, AttributeError) as error:
        raise UserError(f"method {name!r}: cannot import {attribute!r} from {source!r}: {error}") from None


def get_method(name: str) -> Method:
    """The method registered as `name`, or an attribute imported from `"package.module:attribute"` or
    `"path/to/file.py:attribute"` (a script outside any installed package, e.g. a training example).

    `package.module` is found as `python -m package.module` would find it: in the current working
    directory first, then on sys.path.

    An imported `Method` is returned as it is (with its own name); any other callable is wrapped as a
    Method named `name`.

    Raises:
        ValueError: no such method (the message lists the registered names), or the import fails.
    """
    return _METHODS.get(name)
