"""Approximate inner-product search with FAISS for large indexes: faiss-hnsw (a graph over vectors
kept in 8 bits a dimension by default) and faiss-ivfpq (inverted lists of product-quantised codes,
the candidates re-scored with better-kept vectors). Parameters: the [faiss] config section.

Both encodings learn from data (the scalar quantiser's ranges, the lists' centroids, the
sub-quantisers), so the vectors added first wait until there are train_size of them, or until the
first search or save, and are then trained on and indexed together; later ones (AddModels) are
encoded with what was learnt, waiting (up to ADD_BATCH of them) for a search or a save, so that a
large build adds them in parallel batches. Fewer than MIN_TRAIN vectors are searched exactly.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from pathlib import Path

import faiss
import numpy as np

from .backend import IndexBackend, StoredModel, checked_k, checked_matrix, empty_result
from .backend_config import FaissConfig, pq_sub_quantisers
from .faiss_backend import read_inner_product_index

MIN_TRAIN = 2  # a quantiser with two centroids needs two vectors
ADD_BATCH = 8192  # vectors added after training wait for this many (or a search): FAISS adds a batch in parallel


class FaissApproximate(IndexBackend):
    """An index from a FAISS factory string, trained on the vectors it is given first."""

    def __init__(self, dim: int, config=None):
        super().__init__(dim, config)
        if self.dim < 1:
            raise ValueError(f"{self.name}: dimension must be >= 1, got {self.dim}")
        self.settings: FaissConfig = self.resolved_config(config).faiss
        self._index = None  # trained and searchable
        self._pending: list[np.ndarray] = []  # added before training

    @abstractmethod
    def factory(self, n_train: int) -> str:
        """The FAISS index_factory string for an index trained on n_train vectors."""

    @abstractmethod
    def _configure(self, index) -> None:
        """Set the config's parameters on an index just made (before training) or loaded."""

    expected: tuple[type, ...] = ()  # the FAISS index classes a saved file of this backend holds

    @property
    def ntotal(self) -> int:
        return (int(self._index.ntotal) if self._index is not None else 0) + sum(len(p) for p in self._pending)

    def add(self, vectors: np.ndarray, model: StoredModel | None = None) -> None:
        v = checked_matrix(vectors, self.dim, "vectors", self.name)
        self._pending.append(v)
        pending = sum(len(p) for p in self._pending)
        if pending >= (self.settings.train_size if self._index is None else ADD_BATCH):
            self._ready()

    def search(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        k = checked_k(k, self.name)
        q = checked_matrix(queries, self.dim, "queries", self.name)
        self._ready()
        if self._index is None:
            return _exact(np.concatenate(self._pending) if self._pending else None, q, k)
        scores, ids = self._index.search(q, k)
        return scores, ids

    def save(self, path: Path) -> None:
        self._ready()
        if self._index is None:  # too few to train: kept as they are, trained once loaded and grown
            flat = faiss.IndexFlatIP(self.dim)
            for p in self._pending:
                flat.add(p)
            faiss.write_index(flat, str(path))
        else:
            faiss.write_index(self._index, str(path))

    def load(self, path: Path) -> None:
        index = read_inner_product_index(path, self.dim, self.name)
        if isinstance(index, faiss.IndexFlat):  # saved before there were enough to train on
            self._index, self._pending = None, [index.reconstruct_n(0, index.ntotal)] if index.ntotal else []
            return
        if not isinstance(index, self.expected):
            raise ValueError(f"{self.name}: {path} holds a {type(index).__name__}, not this backend's index")
        self._configure(index)
        self._index, self._pending = index, []

    def _ready(self) -> None:
        """Index the pending vectors: trained on first (at least MIN_TRAIN of them), or encoded as learnt."""
        if not self._pending or (self._index is None and sum(len(p) for p in self._pending) < MIN_TRAIN):
            return
        data = np.concatenate(self._pending)
        if self._index is None:
            index = faiss.index_factory(self.dim, self.factory(len(data)), faiss.METRIC_INNER_PRODUCT)
            self._configure(index)
            index.train(data)
            self._index = index
        self._index.add(data)
        self._pending = []


class FaissHnsw(FaissApproximate):
    name = "faiss-hnsw"
    expected = (faiss.IndexHNSW,)

    def factory(self, n_train: int) -> str:
        storage = {"flat": "", "fp16": "_SQfp16", "sq8": "_SQ8"}[self.settings.hnsw_storage]
        return f"HNSW{self.settings.hnsw_m}{storage}"

    def _configure(self, index) -> None:
        index.hnsw.efSearch = self.settings.hnsw_ef_search
        index.hnsw.efConstruction = self.settings.hnsw_ef_construction


class FaissIvfPq(FaissApproximate):
    name = "faiss-ivfpq"
    expected = (faiss.IndexIVFPQ, faiss.IndexRefine)

    def factory(self, n_train: int) -> str:
        s = self.settings
        nlist = s.ivf_nlist or max(1, min(int(4 * math.sqrt(n_train)), n_train // 39))
        m = pq_sub_quantisers(self.dim, s.pq_m)
        # 8-bit sub-quantisers (256 centroids each) once there are 256 vectors to train them on.
        nbits = max(1, min(8, int(math.log2(n_train))))
        refine = {"none": "", "sq8": ",Refine(SQ8)", "fp16": ",Refine(SQfp16)", "flat": ",RFlat"}[s.refine]
        return f"IVF{min(nlist, n_train)},PQ{m}x{nbits}{refine}"

    def _configure(self, index) -> None:
        ivf = faiss.extract_index_ivf(index)
        ivf.nprobe = self.settings.ivf_nprobe
        if isinstance(pq := faiss.downcast_index(ivf), faiss.IndexIVFPQ):
            pq.do_polysemous_training = False  # minutes of annealing for a Hamming filter not used
        if isinstance(index, faiss.IndexRefine):
            index.k_factor = self.settings.refine_factor


def _exact(data: np.ndarray | None, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    if data is None or len(data) == 0:
        return empty_result(len(q), k)
    scores, ids = faiss.knn(q, data, min(k, len(data)), metric=faiss.METRIC_INNER_PRODUCT)
    pad_s, pad_i = empty_result(len(q), k)
    pad_s[:, : ids.shape[1]], pad_i[:, : ids.shape[1]] = scores, ids
    return pad_s, pad_i
