"""services.core.lru: what is kept, what goes first, and the content keys."""

from __future__ import annotations

import numpy as np
import pytest

from services.core.lru import Lru, digest


def test_the_least_recently_used_goes_first_and_a_kept_value_is_not_made_again():
    made = []
    cache: Lru[str] = Lru(2)

    def make(key):
        return lambda: made.append(key) or key.upper()

    assert [cache.get(k, make(k)) for k in ("a", "b", "a", "c", "a", "b")] == ["A", "B", "A", "C", "A", "B"]
    assert made == ["a", "b", "c", "b"]  # "b" was the least recently used when "c" came
    assert len(cache) == 2 and (cache.hits, cache.misses) == (2, 4)


def test_size_zero_keeps_nothing_and_a_negative_size_is_refused():
    cache: Lru[int] = Lru(0)
    assert cache.get("k", lambda: 1) == 1 and len(cache) == 0
    with pytest.raises(ValueError, match="cache size"):
        Lru(-1)


def test_digest_follows_contents_shape_and_dtype():
    a = np.arange(6, dtype=np.float64)
    assert digest(a) == digest(a.copy())
    assert digest(a) != digest(a.reshape(2, 3))
    assert digest(a) != digest(a.astype(np.float32))
    b = a.copy()
    b[5] += 1e-12
    assert digest(a) != digest(b)
    assert digest(a, a) != digest(a)
