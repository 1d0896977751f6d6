"""A small thread-safe least-recently-used cache, and content keys for arrays.

Services keep here what every call would otherwise compute again from the same input: a model's
ICP target and KD-tree (services.align), a database view's thumbnail (services.session), the
descriptors of a refinement ring (services.retrieval). The order and eviction are
cachetools.LRUCache's; this adds the lock and get-or-make. A value is made outside the lock, so one
slow make does not hold up the others; two threads missing the same key at once both make it and
the second's value is kept (values are pure functions of their keys).
"""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

import cachetools
import numpy as np

V = TypeVar("V")


class Lru(Generic[V]):
    """At most `size` values; the least recently used goes first. size 0 keeps nothing."""

    def __init__(self, size: int):
        if size < 0:
            raise ValueError(f"cache size must be >= 0, got {size}")
        self.size = size
        self._items: cachetools.LRUCache = cachetools.LRUCache(maxsize=max(size, 1))
        self._lock = threading.Lock()
        self.hits = self.misses = 0

    def peek(self, key: Hashable) -> V | None:
        """The value kept for key (now the most recently used), or None."""
        with self._lock:
            value = self._items.get(key)
            self.hits += value is not None
            return value

    def get(self, key: Hashable, make: Callable[[], V]) -> V:
        """The value kept for key, or make()'s, kept."""
        with self._lock:
            value = self._items.get(key)
            if value is not None:
                self.hits += 1
                return value
            self.misses += 1
        value = make()
        if self.size:
            with self._lock:
                self._items[key] = value
        return value

    def __len__(self) -> int:
        return len(self._items)


def digest(*arrays: np.ndarray) -> bytes:
    """A key for the arrays' contents (shape, dtype and bytes): equal arrays, equal keys."""
    h = hashlib.blake2b(digest_size=16)
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.digest()
