from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from services.core.config import ServiceConfig
from services.core.defaults import LINE_MODE, METRICS_PORTS, PORTS, VIEW_SET, local_address

from .backend_config import FaissConfig, MilvusConfig
from .class_pooling import ClassPooling
from .fit_sample import check_fit_models
from .query_turns import QueryTurns
from .view_refinement import ViewRefinement


@dataclass(frozen=True)
class RetrievalConfig(ServiceConfig):
    port: int = PORTS["retrieval"]
    metrics_port: int | None = METRICS_PORTS["retrieval"]
    index_dir: Path | None = None  # written by `cloudsketch index build`
    # Entry point in cloudsketch.descriptors (the index build's default). galif-cnn: galif-bof and a
    # small CNN trained at build time, their cosines summed; "galif-bof" is the paper's (OpenSSE's).
    descriptor: str = "galif-cnn"
    # Entry point in cloudsketch.index_backends (the index build's): faiss-flat (exact, in this
    # process), faiss-hnsw or faiss-ivfpq (approximate, [faiss]), milvus (shared by every replica, [milvus]).
    backend: str = "faiss-flat"
    # OpenSSE's 102 plus two rings near the poles (services.core.views.polar_142); "opensse-102" is
    # the paper's set, the baseline measured beside it in BENCHMARKS.md.
    view_set: str = VIEW_SET
    line_mode: str = LINE_MODE
    vocab_size: int = 1000
    # The index build fits the descriptor on at most this many models, spread over the listing
    # (services.retrieval.fit_sample), and only encodes the rest: the fit holds its models'
    # inputs in memory (about 9 MB a model with galif-cnn on polar-142). Above the 300 PSB meshes,
    # so their indexes are fitted on every model.
    fit_models: int = 500
    # Class pooling (services.retrieval.class_pooling): each model's score blended with its
    # category's `class_pooling_top` best; 0 ranks models by their own scores alone.
    class_pooling: float = 0.7
    class_pooling_top: int = 4
    # Query turns (services.retrieval.query_turns): the sketch is also searched turned by these
    # angles (degrees, counter-clockwise, 0 first), a turned match losing query_turn_penalty; (0,):
    # off. [0, 90, 270] finds models stored on their side; every 30 degrees (12 turns, each one
    # more descriptor and scan of the index) finds sketches drawn turned by any angle.
    query_turns: tuple = (0,)
    query_turn_penalty: float = 0.03
    # Coarse-to-fine turns: these offsets (degrees) also searched around the turns the
    # query_turn_fine_leaders best hits matched at; () off. BENCHMARKS.md measures [-10, -5, 5, 10]
    # (less than turns every 15 degrees gain for as many descriptions).
    query_turn_fine: tuple = ()
    query_turn_fine_leaders: int = 3
    # View refinement (services.retrieval.view_refinement): the refine_top best models re-scored at
    # refine_ring views refine_ring_deg around their best view, drawn by the render service at
    # render_address (search goes on unrefined, logged, when it cannot draw); refine_top = 0: off.
    refine_top: int = 4
    refine_ring: int = 6
    refine_ring_deg: float = 6.0
    render_address: str = local_address("render")  # AddModels renders new models there
    # FAISS and PyTorch threads per search: gRPC already serves queries in parallel, and small
    # searches gain nothing from OpenMP while oversubscribed cores lose a lot.
    search_threads: int = 1
    faiss: FaissConfig = field(default_factory=FaissConfig)  # [faiss]
    milvus: MilvusConfig = field(default_factory=MilvusConfig)  # [milvus]

    def __post_init__(self):
        super().__post_init__()
        self.pooling  # noqa: B018 - ClassPooling refuses a bad class_pooling setting at load time
        self.turns  # noqa: B018 - and QueryTurns bad query turns
        self.refinement  # noqa: B018 - and ViewRefinement bad refine_* settings
        check_fit_models(self.fit_models)

    @property
    def pooling(self) -> ClassPooling:
        return ClassPooling(self.class_pooling, self.class_pooling_top)

    @property
    def turns(self) -> QueryTurns:
        return QueryTurns(
            tuple(self.query_turns),
            self.query_turn_penalty,
            fine=tuple(self.query_turn_fine),
            fine_leaders=self.query_turn_fine_leaders,
        )

    @property
    def refinement(self) -> ViewRefinement:
        return ViewRefinement(self.refine_top, self.refine_ring, self.refine_ring_deg)
