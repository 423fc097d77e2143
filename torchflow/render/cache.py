"""Values derived from live objects, kept while those objects live.

Image formation derives data from the scene's own objects (a mip pyramid from a texture, an atlas from a
set of textures, silhouette topology from the packed meshes) that would cost more to rebuild every frame
than to render it. `IdentityCache` holds such values keyed by the identity of the objects they come from
(never by their contents, and never by private tensor fields), drops an entry as soon as one of its
objects is garbage-collected, and keeps at most `size` entries, least recently used first out. It may be
read and filled from several threads at once (a value is then built at most once per thread that misses).
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from typing import Any

__all__ = ["IdentityCache"]


class IdentityCache:
    """A small LRU cache keyed by the identity of objects (held weakly) and a hashable extra key."""

    def __init__(self, size: int):
        if size < 1:
            raise ValueError(f"IdentityCache size must be >= 1, got {size}")
        self.size = size
        self._entries: OrderedDict = OrderedDict()
        self._lock = threading.RLock()  # re-entered by a weakref callback run by a collection in `get`

    def get(self, sources: Sequence[Any], extra: Hashable, build: Callable[[], Any]) -> Any:
        """The value derived from `sources` (compared by identity) and `extra`, built on first use."""
        key = (tuple(id(s) for s in sources), extra)
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None and all(ref() is s for ref, s in zip(entry[0], sources, strict=True)):
                self._entries.move_to_end(key)
                return entry[1]
        value = build()  # outside the lock: builds of other entries go on meanwhile
        refs = tuple(weakref.ref(s, lambda _ref, key=key: self._forget(key)) for s in sources)
        with self._lock:
            self._entries[key] = (refs, value)
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)
        return value

    def _forget(self, key) -> None:
        with self._lock:
            self._entries.pop(key, None)

    def __len__(self) -> int:
        return len(self._entries)
