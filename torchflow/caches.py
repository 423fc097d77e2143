"""The caches of torchflow, behind one mechanism that can clear them all (`clear_caches`).

Two kinds: `IdentityCache` for values derived from live objects, and `memoize` for pure functions of
hashable arguments (the procedural meshes and textures, built once per argument set). Every cache made
through this module is registered, and `clear_caches()` empties them all: results are the same after a
clear (each value is rebuilt from its inputs), only the time to rebuild it is spent again.

Values derived from live objects, kept while those objects live:

Image formation derives data from the scene's own objects (a mip pyramid from a texture, an atlas from a
set of textures, silhouette topology from the packed meshes) that would cost more to rebuild every frame
than to render it. `IdentityCache` holds such values keyed by the identity of the objects they come from
(never by their contents, and never by private tensor fields), drops an entry as soon as one of its
objects is garbage-collected, and keeps at most `size` entries, least recently used first out. It may be
read and filled from several threads at once (threads that miss the same entry at once each build it).
"""

from __future__ import annotations

import functools
import weakref
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from typing import Any

__all__ = ["IdentityCache", "clear_caches", "memoize"]

_REGISTRY: list = []  # every cache made here, each with a clear() method


def clear_caches() -> None:
    """Empty every cache of torchflow (`IdentityCache`s and `memoize`d functions); results are unchanged."""
    for cache in _REGISTRY:
        cache.clear()


def memoize(maxsize: int, typed: bool = False) -> Callable:
    """`functools.lru_cache(maxsize, typed)`, registered so that `clear_caches` empties it.

    The cached values are shared between callers: a memoized function must return values its callers
    do not modify (tensors are handed out as they are, not copied).
    """

    def decorate(function: Callable) -> Callable:
        cached = functools.lru_cache(maxsize=maxsize, typed=typed)(function)
        _REGISTRY.append(_LruClear(cached))
        return cached

    return decorate


class _LruClear:
    """The registry's handle on one lru_cache: holds it and clears it."""

    def __init__(self, cached):
        self.cached = cached

    def clear(self) -> None:
        self.cached.cache_clear()


class IdentityCache:
    """A small LRU cache keyed by the identity of objects (held weakly) and a hashable extra key."""

    def __init__(self, size: int):
        if size < 1:
            raise ValueError(f"IdentityCache size must be >= 1, got {size}")
        self.size = size
        self._entries: OrderedDict = OrderedDict()
        _REGISTRY.append(self)

    def clear(self) -> None:
        """Drop every entry."""
        self._entries.clear()

    def get(self, sources: Sequence[Any], extra: Hashable, build: Callable[[], Any]) -> Any:
        """The value derived from `sources` (compared by identity) and `extra`, built on first use."""
        key = (tuple(id(s) for s in sources), extra)
        # No lock: each step on the dict is one operation under the global interpreter lock, and a step
        # that finds its entry gone (evicted by another thread, or popped by a weakref callback) lets it
        # go. A lock would let a collection that runs a finaliser inside `get` wait on another thread
        # that waits on the lock.
        entry = self._entries.get(key)
        if entry is not None and all(ref() is s for ref, s in zip(entry[0], sources, strict=True)):
            try:
                self._entries.move_to_end(key)
            except KeyError:
                pass
            return entry[1]
        value = build()
        refs = tuple(weakref.ref(s, lambda _ref, key=key: self._entries.pop(key, None)) for s in sources)
        self._entries[key] = (refs, value)
        while len(self._entries) > self.size:
            try:
                self._entries.popitem(last=False)
            except KeyError:
                break
        return value

    def __len__(self) -> int:
        return len(self._entries)
