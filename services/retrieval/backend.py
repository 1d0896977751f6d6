"""The index-backend plugin interface (entry-point group plugins.INDEX_BACKENDS).

A backend holds the views' vectors. A local one (faiss-*) holds them in this process and is saved
into the index directory; a shared one (milvus) holds them in a vector engine that several
retrieval replicas use at once. So that every replica also knows what a view it finds belongs to,
add() hands a shared backend the model's catalogue entry and view directions with its vectors, and
added_elsewhere() gives back what other processes added since: the index appends those to its own
catalogue before it searches (services.retrieval.index). Local backends ignore the one and answer
nothing to the other.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from services.core import plugins

from .records import CatalogEntry

if TYPE_CHECKING:
    from .config import RetrievalConfig


@dataclass(frozen=True)
class StoredModel:
    """What a shared backend keeps beside a model's vectors: its catalogue entry and the unit
    direction (V, 3) of each of its V views, in the order of its vectors."""

    entry: CatalogEntry
    directions: np.ndarray


class IndexBackend(ABC):
    """Nearest-neighbour search over L2-normalised float32 vectors, by inner product.

    Row ids are positions in this process's insertion order (0..ntotal-1); the index maps them to
    views. Approximate backends may miss some of the true nearest rows, and may return fewer than k
    (id -1 where fewer) when k is beyond what they search. config: the retrieval config whose
    sections the backend reads its parameters from (None: the environment's and CLOUDSKETCH_CONFIG's).
    """

    name: str = "abstract"

    def __init__(self, dim: int, config: RetrievalConfig | None = None):
        self.dim = int(dim)

    @staticmethod
    def resolved_config(config: RetrievalConfig | None) -> RetrievalConfig:
        """The config a backend was given, or the retrieval service's (its files and environment)."""
        if config is not None:
            return config
        from .server import load_config  # the server imports the backends

        return load_config()

    @property
    @abstractmethod
    def ntotal(self) -> int:
        """Number of vectors this process can search (a shared backend: those it has caught up with)."""

    @abstractmethod
    def add(self, vectors: np.ndarray, model: StoredModel | None = None) -> None:
        """Append (N, dim) float32 vectors; model: whose views they are (a shared backend needs it)."""

    @abstractmethod
    def search(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(Q, dim) -> scores (Q, k) and row ids (Q, k), best first; id -1 where fewer."""

    def scores(self, queries: np.ndarray) -> np.ndarray:
        """(Q, ntotal) float32: each query's score at every row, in row order; -inf at a row the
        backend did not score (an approximate backend's misses). What ranking over every model
        reads (class pooling, turns). This default asks search() for every row; an exact backend
        may compute the products directly and skip ordering them."""
        q = checked_matrix(queries, self.dim, "queries", self.name)
        total = self.ntotal
        out = np.full((len(q), total), -np.inf, dtype=np.float32)
        if total == 0:
            return out
        found, ids = self.search(q, total)
        for t in range(len(q)):
            keep = (ids[t] >= 0) & (ids[t] < total)
            out[t, ids[t][keep]] = found[t][keep]
        return out

    @abstractmethod
    def save(self, path: Path) -> None:
        """Write the index (a shared backend: where its vectors are, and its row order) to one file."""

    @abstractmethod
    def load(self, path: Path) -> None:
        """Read what save() wrote."""

    def added_elsewhere(self) -> list[StoredModel]:
        """Models other processes added to a shared backend since this one last looked, their views
        now at the next row ids in order. A local backend: none."""
        return []

    @classmethod
    def contract_violations(cls) -> list[str]:
        """What the ABC cannot check: add() must take the model its vectors belong to."""
        if "model" not in inspect.signature(cls.add).parameters:
            return ["add() takes no model argument (add(vectors, model=None))"]
        return []


def make_backend(name: str, dim: int, config: RetrievalConfig | None = None) -> IndexBackend:
    """An empty index backend plugin `name` for vectors of dimension dim, set up from config."""
    return plugins.create(plugins.INDEX_BACKENDS, name, IndexBackend, dim, config)


def checked_matrix(vectors: np.ndarray, dim: int, what: str, backend: str) -> np.ndarray:
    """vectors as a contiguous (N, dim) float32 matrix (one vector: one row), refused with a
    ValueError naming the backend when of another shape or not finite."""
    v = np.asarray(vectors)
    if v.ndim == 1:
        v = v[None, :]
    if v.ndim != 2 or v.shape[1] != dim:
        raise ValueError(f"{backend}: {what} must be (N, {dim}), got shape {np.shape(vectors)}")
    if not np.isfinite(v).all():
        raise ValueError(f"{backend}: {what} contain NaN or infinite values")
    return np.ascontiguousarray(v, dtype=np.float32)


def checked_k(k: int, backend: str) -> int:
    if int(k) < 1:
        raise ValueError(f"{backend}: k must be >= 1, got {k}")
    return int(k)


def empty_result(queries: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """What a search of an empty backend answers: no rows."""
    return np.full((queries, k), -np.inf, dtype=np.float32), np.full((queries, k), -1, dtype=np.int64)
