"""Exact inner-product search with FAISS (IndexFlatIP): vectors are L2-normalised, so cosine."""

from __future__ import annotations

from pathlib import Path

import faiss
import numpy as np

from .backend import IndexBackend, StoredModel, checked_k, checked_matrix, empty_result


class FaissFlat(IndexBackend):
    name = "faiss-flat"

    def __init__(self, dim: int, config=None):
        super().__init__(dim, config)
        self.validate()
        self._index = faiss.IndexFlatIP(self.dim)
        self._all_rows = np.zeros(0, dtype=np.int64)  # 0..ntotal-1, what scores() asks for

    def validate(self) -> None:
        if self.dim < 1:
            raise ValueError(f"{self.name}: dimension must be >= 1, got {self.dim}")

    @property
    def ntotal(self) -> int:
        return int(self._index.ntotal)

    def add(self, vectors: np.ndarray, model: StoredModel | None = None) -> None:
        self._index.add(checked_matrix(vectors, self.dim, "vectors", self.name))

    def search(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        k = checked_k(k, self.name)
        q = checked_matrix(queries, self.dim, "queries", self.name)
        if self.ntotal == 0:
            return empty_result(len(q), k)
        scores, ids = self._index.search(q, k)
        return scores, ids

    def scores(self, queries: np.ndarray) -> np.ndarray:
        """Every row's inner product, without search()'s ordering of all of them (a heap as long
        as the index: 19 against 12 ms on 42,600 views of 1,128 dimensions, one thread)."""
        q = checked_matrix(queries, self.dim, "queries", self.name)
        total = self.ntotal
        out = np.empty((len(q), total), dtype=np.float32)
        if total == 0:
            return out
        if len(self._all_rows) != total:
            self._all_rows = np.arange(total, dtype=np.int64)
        for t in range(len(q)):
            self._index.compute_distance_subset(
                1, faiss.swig_ptr(q[t]), total, faiss.swig_ptr(out[t]), faiss.swig_ptr(self._all_rows)
            )
        return out

    def save(self, path: Path) -> None:
        faiss.write_index(self._index, str(path))

    def load(self, path: Path) -> None:
        self._index = read_inner_product_index(path, self.dim, self.name)


def read_inner_product_index(path: Path, dim: int, backend: str):
    """A FAISS index file, refused unless it holds dim-dimensional vectors searched by inner product."""
    index = faiss.read_index(str(path))
    if index.d != dim:
        raise ValueError(f"{backend}: {path} holds {index.d}-d vectors, expected {dim}")
    if index.metric_type != faiss.METRIC_INNER_PRODUCT:
        raise ValueError(f"{backend}: {path} is not an inner-product index")
    return index
