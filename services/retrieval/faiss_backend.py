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
