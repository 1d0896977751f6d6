from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from services.core.config import ServiceConfig


@dataclass(frozen=True)
class RetrievalConfig(ServiceConfig):
    port: int = 50052
    index_dir: Path | None = None  # written by `cloudsketch index build`
    # Entry point in cloudsketch.descriptors (the index build's default). galif-cnn: galif-bof and a
    # small CNN trained at build time, their cosines summed; "galif-bof" is the paper's (OpenSSE's).
    descriptor: str = "galif-cnn"
    backend: str = "faiss-flat"  # entry point in cloudsketch.index_backends
    # OpenSSE's 102 plus two rings near the poles (services.core.views.polar_142); "opensse-102" is
    # the paper's set, the baseline measured beside it in BENCHMARKS.md.
    view_set: str = "polar-142"
    line_mode: str = "contours+creases"
    vocab_size: int = 1000
    render_address: str = "127.0.0.1:50051"  # AddModels renders new models there
    # FAISS threads per search: gRPC already serves queries in parallel, and small searches
    # gain nothing from OpenMP while oversubscribed cores lose a lot.
    search_threads: int = 1
