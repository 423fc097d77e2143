"""IdentityCache: values kept while their source objects live, safe to use from several threads."""

from __future__ import annotations

import gc
import sys
import threading

from torchflow.caches import IdentityCache


class Source:
    """A weak-referenceable object to key on."""


def test_value_kept_while_the_source_lives_and_dropped_after():
    cache = IdentityCache(4)
    source, built = Source(), []
    assert cache.get([source], "k", lambda: built.append(1) or 7) == 7
    assert cache.get([source], "k", lambda: built.append(1) or 8) == 7
    assert built == [1] and len(cache) == 1
    del source
    gc.collect()
    assert len(cache) == 0


def test_least_recently_used_goes_first():
    cache = IdentityCache(2)
    a, b, c = Source(), Source(), Source()
    cache.get([a], None, lambda: "a")
    cache.get([b], None, lambda: "b")
    cache.get([a], None, lambda: "a again")  # a is now the most recent
    cache.get([c], None, lambda: "c")
    assert cache.get([a], None, lambda: "rebuilt") == "a"
    assert cache.get([b], None, lambda: "rebuilt") == "rebuilt"


def test_threads_filling_and_dropping_at_once_see_their_own_values():
    cache = IdentityCache(3)  # far fewer entries than keys: every thread evicts the others' entries
    errors = []

    def work(seed: int) -> None:
        try:
            sources = [Source() for _ in range(3)]
            for i in range(3000):
                if i % 7 == 0:  # a source dies: its weakref callback pops its entries
                    sources[i % 3] = Source()
                source = sources[i % 3]
                key = (seed, id(source))
                assert cache.get([source], key, lambda key=key: key) == key  # found again or rebuilt
        except Exception as error:
            errors.append((seed, error))

    threads = [threading.Thread(target=work, args=(seed,)) for seed in range(4)]
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads between almost every two steps of `get`
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    finally:
        sys.setswitchinterval(interval)
    assert errors == []
    assert len(cache) <= 3


def test_clear_caches_empties_every_registered_cache():
    from torchflow.caches import clear_caches, memoize

    calls = []

    @memoize(maxsize=4)
    def square(x):
        calls.append(x)
        return x * x

    cache = IdentityCache(4)
    source = Source()
    cache.get([source], "k", lambda: 1)
    assert square(3) == 9 and square(3) == 9 and calls == [3]
    clear_caches()
    assert len(cache) == 0
    assert square(3) == 9 and calls == [3, 3]
