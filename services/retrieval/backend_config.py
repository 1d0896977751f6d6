"""The index backends' own config sections: [faiss] for the approximate FAISS backends, [milvus] for
the Milvus one (CLOUDSKETCH_FAISS_*, CLOUDSKETCH_MILVUS_*). Build-time parameters are fixed when the
index is built (saved with it); search-time ones apply whenever an index is opened."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

STORAGES = ("flat", "fp16", "sq8")  # how faiss-hnsw keeps each vector: float32, float16 or 8 bits a dimension
REFINES = ("none", "fp16", "sq8", "flat")  # what faiss-ivfpq re-scores its candidates with


@dataclass(frozen=True)
class FaissConfig:
    # faiss-hnsw: graph degree and build-time beam (build), search beam (search; the index asks for
    # 256 rows, and a beam of twice that finds nearly all the true ones, BENCHMARKS.md); each vector
    # kept as `hnsw_storage`: sq8 takes a quarter of float32's memory.
    hnsw_m: int = 16
    hnsw_ef_construction: int = 64
    hnsw_ef_search: int = 512
    hnsw_storage: str = "sq8"
    # faiss-ivfpq: ivf_nlist lists (0: 4 sqrt(N) of the vectors it is trained on), ivf_nprobe of
    # them searched; pq_m sub-quantisers of 8 bits (0: one per 8 dimensions, a divisor of the
    # dimension); the candidates, refine_factor x k, re-scored with vectors kept as `refine`.
    ivf_nlist: int = 0
    ivf_nprobe: int = 32
    pq_m: int = 0
    refine: str = "sq8"
    refine_factor: int = 4
    # Trained encodings learn from the first train_size vectors added (or all, at the first search or save).
    train_size: int = 200_000

    def __post_init__(self):
        for name in ("hnsw_m", "hnsw_ef_construction", "hnsw_ef_search", "ivf_nprobe", "refine_factor", "train_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"[faiss] {name} must be >= 1, got {getattr(self, name)!r}")
        for name in ("ivf_nlist", "pq_m"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"[faiss] {name} must be >= 0 (0: automatic), got {getattr(self, name)!r}")
        if self.hnsw_storage not in STORAGES:
            raise ValueError(f"[faiss] hnsw_storage must be one of {', '.join(STORAGES)}, got {self.hnsw_storage!r}")
        if self.refine not in REFINES:
            raise ValueError(f"[faiss] refine must be one of {', '.join(REFINES)}, got {self.refine!r}")


CONSISTENCY_LEVELS = ("Strong", "Bounded", "Session", "Eventually")  # Milvus' own names


@dataclass(frozen=True)
class MilvusConfig:
    # Where the collection is: a server ("http://milvus:19530"), or a Milvus Lite data directory
    # ("/data/views.db"); empty: the URI the index was built with, else a Milvus Lite directory
    # under $XDG_DATA_HOME/cloudsketch/milvus (nothing to start; one process at a time).
    uri: str = ""
    # Credentials ("user:password" or an API key), inline or read from a file (a Kubernetes Secret).
    token: str = ""
    token_file: Path | None = None
    db_name: str = ""
    # The collection of the views; empty: a new one per built index, named in the index.
    collection: str = ""
    # Milvus' own index over the vectors, built with the collection: HNSW, IVF_FLAT, IVF_SQ8,
    # IVF_PQ (server), FLAT or AUTOINDEX; its build parameters and search parameters.
    index_type: str = "HNSW"
    hnsw_m: int = 16
    ef_construction: int = 64
    ef: int = 512
    nlist: int = 1024
    nprobe: int = 32
    pq_m: int = 0  # IVF_PQ's sub-quantisers (0: one per 8 dimensions)
    timeout_s: float = 30.0  # for each call to Milvus
    # What searches and the catch-up's queries wait for (Milvus' consistency levels). Session: this
    # replica's own additions at once, another's as soon as the server has them (found within 0.4 s
    # after the other's add on a 2.3 standalone, BENCHMARKS.md), a search in about 13 ms; Strong:
    # every replica's additions guaranteed, but a 2.3 server answers only at its next time tick
    # (about 190 ms a search and each catch-up query); Bounded, Eventually: no wait at all.
    consistency: str = "Session"

    def __post_init__(self):
        if self.consistency not in CONSISTENCY_LEVELS:
            levels = ", ".join(CONSISTENCY_LEVELS)
            raise ValueError(f"[milvus] consistency must be one of {levels}, got {self.consistency!r}")
        for name in ("hnsw_m", "ef_construction", "ef", "nlist", "nprobe"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"[milvus] {name} must be >= 1, got {getattr(self, name)!r}")
        if self.timeout_s <= 0:
            raise ValueError(f"[milvus] timeout_s must be > 0, got {self.timeout_s!r}")

    def credentials(self) -> str:
        if self.token_file is not None:
            try:
                return Path(self.token_file).read_text().strip()
            except OSError as exc:
                raise ValueError(f"[milvus] token_file {self.token_file}: {exc}") from None
        return self.token


def pq_sub_quantisers(dim: int, configured: int = 0) -> int:
    """Product quantisation's sub-quantisers for dim: the configured number, else the divisor of dim
    nearest dim / 8 (8 dimensions each: a byte per 8 float32 of them)."""
    m = int(configured) or min((d for d in range(1, dim + 1) if dim % d == 0), key=lambda d: (abs(d - dim / 8), d))
    if dim % m:
        raise ValueError(f"pq_m = {m} does not divide the dimension {dim}")
    return m
