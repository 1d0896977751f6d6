from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from services.core.config import ServiceConfig

from .class_pooling import ClassPooling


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
    # Class pooling (services.retrieval.class_pooling): each model's score blended with its
    # category's `class_pooling_top` best; 0 ranks models by their own scores alone.
    class_pooling: float = 0.7
    class_pooling_top: int = 4
    render_address: str = "127.0.0.1:50051"  # AddModels renders new models there
    # FAISS threads per search: gRPC already serves queries in parallel, and small searches
    # gain nothing from OpenMP while oversubscribed cores lose a lot.
    search_threads: int = 1

    def __post_init__(self):
        self.pooling  # noqa: B018 - ClassPooling refuses a bad class_pooling setting at load time

    @property
    def pooling(self) -> ClassPooling:
        return ClassPooling(self.class_pooling, self.class_pooling_top)
