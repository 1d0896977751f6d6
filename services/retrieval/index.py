"""The sketch index: the catalogue of every indexed view of every model, its category calibration,
and the one search over them.

Ranking is in services.retrieval.ranking, the files on disk in services.retrieval.persistence, the
index build in services.retrieval.build. Independent of gRPC; one lock guards mutation and search so
server threads may share it.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from services.core import formats
from services.core.camera import DEFAULT_DISTANCE, Camera
from services.core.lru import Lru

from . import persistence, ranking, view_refinement
from .backend import IndexBackend, StoredModel
from .class_pooling import ClassPooling
from .descriptor import Descriptor
from .query_turns import QueryTurns, turn_image
from .records import VIEW_DTYPE, CatalogEntry, Hit
from .thumbnail_store import ThumbnailStore
from .view_refinement import ViewDrawer, ViewRefinement

REFINED_RINGS_KEPT = 2048  # described rings of view refinement (6 views of galif-cnn's 1,128 floats: 27 KB each)


@dataclass(frozen=True)
class SearchOptions:
    """How SketchIndex.search ranks.

    k models, best first (a model scores its best view's cosine); views_per_model > 1: up to that
    many hits (distinct views, best first) per model, grouped by model. category: that category's
    models only (exact, case-sensitive; None or "": all). pooling blends each model's score with its
    category's (services.retrieval.class_pooling; hits then carry the blended scores; no effect within
    one category). turns: the sketch also searched turned (services.retrieval.query_turns; a view
    scores its best turn's). refinement with a drawer: the top models re-scored at views drawn around
    their best (services.retrieval.view_refinement; one hit per model). The index's category turns
    and offsets (category calibration) always apply.
    """

    k: int = 10
    category: str | None = None
    views_per_model: int = 1
    pooling: ClassPooling | None = None
    turns: QueryTurns | None = None
    refinement: ViewRefinement | None = None
    drawer: ViewDrawer | None = None

    def __post_init__(self):
        if not isinstance(self.k, (int, np.integer)) or self.k < 1:
            raise ValueError(f"k must be a positive integer, got {self.k!r}")
        if not isinstance(self.views_per_model, (int, np.integer)) or self.views_per_model < 1:
            raise ValueError(f"views_per_model must be a positive integer, got {self.views_per_model!r}")
        if self.refines and self.views_per_model > 1:
            raise ValueError("view refinement re-scores one hit per model: views_per_model must be 1")

    @property
    def refines(self) -> bool:
        return self.refinement is not None and self.refinement.active and self.drawer is not None

    @property
    def pools(self) -> bool:
        """Whether class pooling changes the scores (it has no effect within one category)."""
        return self.pooling is not None and self.pooling.active and not self.category


@dataclass(frozen=True)
class QueryVectors:
    """A sketch's descriptor vectors, computed already (SketchIndex.query_vectors): one per turn the
    search tries (turns.all_degrees of SketchIndex.turns_for(options.turns), the sketch as drawn first)."""

    vectors: np.ndarray  # (turns, dim); (dim,) for the sketch as drawn alone


class SketchIndex:
    def __init__(
        self,
        descriptor: Descriptor,
        backend: IndexBackend,
        view_set_name: str,
        camera_params: dict | None = None,
        created: str | None = None,
    ):
        if backend.dim != descriptor.dim:
            raise ValueError(
                f"backend {backend.name} has dimension {backend.dim}, "
                f"descriptor {descriptor.name} gives {descriptor.dim}"
            )
        self.descriptor = descriptor
        self.backend = backend
        self.view_set = str(view_set_name)
        self.camera_params = persistence.json_roundtrip(dict(camera_params or {}))
        self.created = created or persistence.now()
        self._lock = threading.RLock()
        self._models: list[CatalogEntry] = []
        self._by_id: dict[str, int] = {}
        self._categories: dict[str, int] = {}
        self._model_category = np.zeros(0, dtype=np.int32)  # model position -> category code
        self._views = np.zeros(0, dtype=VIEW_DTYPE)
        self._category_turns: dict[str, tuple[int, ...]] = {}
        self._category_offsets: dict[str, float] = {}
        # View refinement's rings, described (services.retrieval.view_refinement): a model's ring
        # around a database view is the same at every search that draws it.
        self.refined_views: Lru[np.ndarray] = Lru(REFINED_RINGS_KEPT)
        self._thumbnails = ThumbnailStore()
        self._first_rows: list[int] = []  # model position -> its first view row

    @classmethod
    def create(
        cls, descriptor: Descriptor, backend: IndexBackend, view_set_name: str, camera_params: dict | None = None
    ) -> SketchIndex:
        """An empty index; backend must be empty and of the descriptor's dimension."""
        if backend.ntotal:
            raise ValueError(f"a new index needs an empty backend, {backend.name} holds {backend.ntotal}")
        return cls(descriptor, backend, view_set_name, camera_params)

    # --- catalogue --------------------------------------------------------------------------
    @property
    def model_count(self) -> int:
        return len(self._models)

    @property
    def view_count(self) -> int:
        return len(self._views)

    def __len__(self) -> int:
        return len(self._models)

    @property
    def models(self) -> list[CatalogEntry]:
        with self._current():
            return list(self._models)

    @property
    def categories(self) -> list[str]:
        with self._current():
            return sorted(self._categories)

    @property
    def views(self) -> np.ndarray:
        """A copy of the view rows (VIEW_DTYPE), row r being the backend's r-th vector."""
        with self._current():
            return self._views.copy()

    def model(self, model_id: str) -> CatalogEntry:
        with self._current():
            if model_id not in self._by_id:
                raise KeyError(f"no model {model_id!r} in the index")
            return self._models[self._by_id[model_id]]

    def info(self) -> dict:
        with self._current():
            return {
                "descriptor": self.descriptor.name,
                "backend": self.backend.name,
                "view_set": self.view_set,
                "models": self.model_count,
                "views": self.view_count,
                "categories": self.categories,
                "created": self.created,
                "category_turns": {c: list(d) for c, d in self._category_turns.items()},
                "category_offsets": dict(self._category_offsets),
            }

    def view_camera(self, direction, roll_deg: float = 0.0) -> Camera:
        """The camera a view direction was rendered with (the index's camera params), turned by a
        hit's roll: the camera that sees the model as the sketch shows it."""
        known = {f.name for f in fields(Camera)} - {"eye", "target", "up", "matrix"}
        kw = {k: v for k, v in self.camera_params.items() if k in known}
        distance = self.camera_params.get("distance", DEFAULT_DISTANCE)
        camera = Camera.from_direction(direction, distance=distance, **kw)
        return camera.rolled(roll_deg) if roll_deg else camera

    # --- adding -------------------------------------------------------------------------------
    def add_model(
        self,
        model_id: str,
        category: str,
        source: str,
        drawings: Sequence[np.ndarray],
        directions,
        faces: int | None = None,
    ) -> CatalogEntry:
        """Encode one drawing per view direction and append them; returns the catalogue entry."""
        self._check_new(model_id, category)
        if len(drawings) == 0:
            raise ValueError(f"model {model_id!r}: no drawings")
        vectors = np.stack([self.descriptor.compute(d) for d in drawings])  # outside the lock
        return self.add_encoded(model_id, category, source, vectors, directions, faces)

    def add_encoded(
        self,
        model_id: str,
        category: str,
        source: str,
        vectors: np.ndarray,
        directions,
        faces: int | None = None,
        thumbnails: Sequence[bytes] = (),
    ) -> CatalogEntry:
        """Append precomputed (V, dim) descriptor vectors of V view directions (V, 3), with the views'
        thumbnails (V PNGs, services.core.thumbnails) when the caller made them."""
        vectors = np.asarray(vectors, dtype=np.float32)
        dirs = _unit_directions(directions, model_id)
        if vectors.ndim != 2 or vectors.shape != (len(dirs), self.backend.dim):
            raise ValueError(
                f"model {model_id!r}: vectors must be ({len(dirs)}, {self.backend.dim}) "
                f"for {len(dirs)} directions, got {vectors.shape}"
            )
        with self._current():
            self._check_new(model_id, category)
            entry = CatalogEntry(
                str(model_id), str(category), str(source), None if faces is None else int(faces), len(dirs)
            )
            self.backend.add(vectors, StoredModel(entry, dirs))
            self._append(entry, dirs, thumbnails)
        return entry

    @contextlib.contextmanager
    def _current(self):
        """The lock, with the catalogue first brought up to date with the models other processes
        added to a shared backend (services.retrieval.backend): every replica then knows every view
        the backend may find."""
        with self._lock:
            for m in self.backend.added_elsewhere():
                self._append(m.entry, m.directions)
            yield

    def _check_new(self, model_id: str, category: str) -> None:
        if not isinstance(model_id, str) or not model_id:
            raise ValueError("model_id must be a non-empty string")
        if not isinstance(category, str) or not category:
            raise ValueError(f"model {model_id!r}: category must be a non-empty string")
        if model_id in self._by_id:
            raise ValueError(f"model {model_id!r} is already in the index")

    def _append(self, entry: CatalogEntry, dirs: np.ndarray, thumbnails: Sequence[bytes] = ()) -> None:
        pos = len(self._models)
        self._first_rows.append(len(self._views))
        self._thumbnails.extend(len(dirs), thumbnails)
        code = self._categories.setdefault(entry.category, len(self._categories))
        rows = np.zeros(len(dirs), dtype=VIEW_DTYPE)
        rows["model"], rows["view"], rows["direction"] = pos, np.arange(len(dirs)), dirs
        self._models.append(entry)
        self._by_id[entry.model_id] = pos
        self._model_category = np.append(self._model_category, np.int32(code))
        self._views = np.concatenate([self._views, rows])

    def thumbnail(self, hit: Hit) -> bytes | None:
        """The build's thumbnail of the hit's view (PNG, services.core.thumbnails.SIDE), turned as the
        hit is when by quarter turns, or None: a hit at a view refinement drew or turned by another
        angle is not that view, and a model added without thumbnails (by another replica of a
        shared backend) has none."""
        quarters = hit.roll_deg / 90.0
        if abs(quarters - round(quarters)) > 1e-6:
            return None
        with self._current():
            pos = self._by_id.get(hit.model_id)
            if pos is None or not 0 <= hit.view_index < self._models[pos].views:
                return None
            row = self._first_rows[pos] + int(hit.view_index)
            if not np.allclose(hit.direction, self._views["direction"][row], atol=1e-6):
                return None
            png = self._thumbnails.get(row)
        if png is None or round(quarters) % 4 == 0:
            return png
        # The hit's camera turns the view counter-clockwise by its roll: so does np.rot90 (a render
        # would light it from the turned camera; the outline is the same).
        return formats.encode_png(np.ascontiguousarray(np.rot90(formats.load_image(png), round(quarters) % 4)))

    # --- search -------------------------------------------------------------------------------
    def search(self, query: np.ndarray | QueryVectors, options: SearchOptions = SearchOptions()) -> list[Hit]:
        """The hits for a sketch (2-D uint8 image) or its QueryVectors, ranked as options say."""
        self._check_category(options.category)
        turns = self.turns_for(options.turns)
        vectors = self._vectors(query, turns)
        k = options.refinement.hits_wanted(options.k) if options.refines else options.k
        hits = self._ranked(vectors, turns, k, options)
        if turns.fine and turns.active and hits and not isinstance(query, QueryVectors):
            turns, vectors = self._finer(query, turns, vectors, hits)
            hits = self._ranked(vectors, turns, k, options)
        if not options.refines:
            return hits
        pool_weight = options.pooling.weight if options.pools else 0.0
        return view_refinement.refine(
            self, vectors[0], hits, options.k, options.refinement, options.drawer, pool_weight, turns
        )

    def query_vectors(self, sketch: np.ndarray, turns: QueryTurns | None = None) -> QueryVectors:
        """The sketch's vectors for a search with these turns (and the index's category calibration)."""
        return QueryVectors(self._vectors(sketch, self.turns_for(turns)))

    def _vectors(self, query: np.ndarray | QueryVectors, turns: QueryTurns) -> np.ndarray:
        """(T, dim) float32: the query's vector at each of turns.all_degrees."""
        if isinstance(query, QueryVectors):
            vectors = np.asarray(query.vectors, dtype=np.float32)
            vectors = vectors.reshape(1, -1) if vectors.ndim == 1 else vectors
            wanted = (len(turns.all_degrees), self.descriptor.dim)
            if vectors.shape != wanted:
                raise ValueError(
                    f"query vectors must be {wanted} (one per turn {turns.all_degrees}), got {vectors.shape}"
                )
            return vectors
        if not turns.active:
            return np.asarray(self.descriptor.compute(query), dtype=np.float32).reshape(1, -1)
        return np.asarray(self.descriptor.compute_many(turns.turned(query)), dtype=np.float32)

    def _finer(self, sketch: np.ndarray, turns: QueryTurns, vectors: np.ndarray, hits: list[Hit]):
        """The coarse-to-fine turns around the leading hits' and their vectors (only the new turns
        described; the coarse ones kept)."""
        finer = turns.finer([h.roll_deg for h in hits])
        described = dict(zip(turns.all_degrees, vectors, strict=True))
        new = [d for d in finer.all_degrees if d not in described]
        if new:
            fresh = self.descriptor.compute_many([turn_image(sketch, d) for d in new])
            described.update(zip(new, np.asarray(fresh, dtype=np.float32), strict=True))
        return finer, np.stack([described[d] for d in finer.all_degrees])

    def _ranked(self, vectors: np.ndarray, turns: QueryTurns, k: int, options: SearchOptions) -> list[Hit]:
        per_model = options.views_per_model
        with self._current():
            total = self.backend.ntotal
            if total == 0:
                return []
            allowed = self._category_filter(options.category)
            if turns.active or options.pools:
                # Every row is scored: a category's score needs its best models wherever they rank,
                # and each row's best turn needs every turn's score.
                row_scores, rolls = self._scored_rows(vectors, turns)
                if options.pools:
                    return ranking.pooled_hits(
                        row_scores,
                        self._model_starts(),
                        self._views,
                        self._models,
                        self._model_category,
                        k,
                        per_model,
                        options.pooling,
                        rolls,
                    )
                scores, rows = ranking.ranked_rows(row_scores)
                return ranking.grouped_hits(
                    scores, rows, self._views, self._models, allowed, k, per_model, rolls[rows]
                )[0]
            # Rows are views, so the top rows may hold few models: widen until k models are whole.
            rows_wanted = min(total, max(256, 8 * k * per_model))
            while True:
                scores, rows = self.backend.search(vectors, rows_wanted)
                hits, found, complete = ranking.grouped_hits(
                    scores[0], rows[0], self._views, self._models, allowed, k, per_model
                )
                if (found >= k and complete) or rows_wanted >= total:
                    return hits
                rows_wanted = min(total, rows_wanted * 4)

    def model_scores(self, vectors: np.ndarray) -> np.ndarray:
        """(V, M): each vector's best plain cosine over each model's views, the models in catalogue
        order (no turns' penalties, no calibration, no pooling): what category calibration ranks
        under every calibration it tries, from one pass over the index."""
        q = np.asarray(vectors, dtype=np.float32).reshape(-1, self.descriptor.dim)
        with self._current():
            if self.backend.ntotal == 0:
                return np.full((len(q), len(self._models)), -np.inf)
            return ranking.best_per_model(self._row_scores(q), self._model_starts())

    def _model_starts(self) -> np.ndarray:
        """Each model position's first row, as ranking reads them (a model's views are consecutive rows)."""
        return np.asarray(self._first_rows, dtype=np.int64)

    def _scored_rows(self, vectors: np.ndarray, turns: QueryTurns) -> tuple[np.ndarray, np.ndarray | None]:
        """Every row's score in catalogue order, and with turns its roll: the score at its best turn."""
        if not turns.active:
            return self._row_scores(vectors)[0], None
        penalties = turns.penalty_table(self._category_names())
        row_scores, turn = ranking.turned_rows(
            self._row_scores(vectors), penalties, self._model_category[self._views["model"]]
        )
        return row_scores, np.array([turns.roll_deg(t) for t in range(len(turns.all_degrees))])[turn]

    def _row_scores(self, vectors: np.ndarray) -> np.ndarray:
        """(Q, views) every view's score for each vector, in catalogue order (under the lock)."""
        scores = self.backend.scores(vectors)
        n = len(self._views)
        if scores.shape[1] < n:  # a shared backend behind the catalogue: those rows unscored
            scores = np.hstack([scores, np.full((len(scores), n - scores.shape[1]), -np.inf, np.float32)])
        return scores[:, :n]

    # --- category calibration (turns and offsets) ---------------------------------------------
    @property
    def category_turns(self) -> dict[str, tuple[int, ...]]:
        """Quarter turns each listed category's views are also searched at (unpenalised): how
        people draw models the database stores on their side (services.retrieval.category_calibration)."""
        with self._lock:
            return dict(self._category_turns)

    @property
    def category_offsets(self) -> dict[str, float]:
        """What each listed category's cosines gain (or lose) in a search (calibrated with the turns)."""
        with self._lock:
            return dict(self._category_offsets)

    def set_category_calibration(self, turns: dict, offsets: dict | None = None) -> None:
        """Replace the category turns and offsets (saved with the index); every category must be in
        the index. Nothing changes when either is refused."""
        checked = QueryTurns((0,), 0.0, tuple(dict(turns).items()), tuple(dict(offsets or {}).items()))
        with self._current():
            unknown = sorted((set(dict(checked.by_category)) | set(dict(checked.offsets))) - set(self._categories))
            if unknown:
                raise ValueError(f"category turns name categories the index does not hold: {', '.join(unknown)}")
            self._category_turns, self._category_offsets = dict(checked.by_category), dict(checked.offsets)

    def turns_for(self, turns: QueryTurns | None) -> QueryTurns:
        """The query turns a search uses: the caller's (or none) with the index's category turns and offsets."""
        with self._lock:
            return (turns or QueryTurns((0,))).with_categories(self._category_turns, self._category_offsets)

    def _category_names(self) -> list[str]:
        """Category names in the order of their codes."""
        return sorted(self._categories, key=self._categories.get)

    def _check_category(self, category: str | None) -> None:
        with self._current():
            self._category_filter(category)

    def _category_filter(self, category: str | None) -> np.ndarray | None:
        """Per model position, True where the model is in `category`; None for no filter."""
        if not category:
            return None
        if category not in self._categories:
            known = ", ".join(sorted(self._categories)) or "none (the index is empty)"
            raise ValueError(f"unknown category {category!r}; known categories: {known}")
        return self._model_category == self._categories[category]

    # --- persistence ------------------------------------------------------------------------
    def save(self, directory: str | os.PathLike) -> Path:
        """Write the index into `directory`, replacing a previous index there as a whole
        (services.retrieval.persistence)."""
        with self._lock:  # one consistent state: no model added half-way through
            described = {
                "view_set": self.view_set,
                "camera": self.camera_params,
                "models": self.model_count,
                "views": self.view_count,
                "categories": self.categories,
                "category_turns": {c: list(d) for c, d in self._category_turns.items()},
                "category_offsets": self._category_offsets,
                "created": self.created,
            }

            def write(tmp: Path) -> None:  # the thumbnails first: write_files lists every file it finds
                self._thumbnails.save(tmp)
                persistence.write_files(tmp, self.descriptor, self.backend, self._views, self._models, described)

            return persistence.save_whole(directory, write)

    @classmethod
    def load(
        cls,
        directory: str | os.PathLike,
        descriptor_factory: persistence.DescriptorFactory | None = None,
        backend_factory: persistence.BackendFactory | None = None,
    ) -> SketchIndex:
        """Open a saved index, refusing (persistence.IndexIntegrityError and subclasses) one that cannot
        be trusted (persistence.read_files, which says what the factories are)."""
        saved = persistence.read_files(directory, descriptor_factory, backend_factory)
        manifest = saved.manifest
        index = cls(
            saved.descriptor, saved.backend, manifest["view_set"], manifest.get("camera"), manifest.get("created")
        )
        index._models = saved.models
        index._by_id = {m.model_id: pos for pos, m in enumerate(saved.models)}
        for m in saved.models:
            index._categories.setdefault(m.category, len(index._categories))
        index._model_category = np.array([index._categories[m.category] for m in saved.models], dtype=np.int32)
        index._views = saved.views
        index._first_rows = np.unique(saved.views["model"], return_index=True)[1].tolist()
        try:
            index._thumbnails = ThumbnailStore.load(directory, len(saved.views))
        except (OSError, ValueError) as exc:
            raise persistence.IndexIntegrityError(f"{directory}: thumbnails: {exc}") from None
        try:
            index.set_category_calibration(manifest.get("category_turns", {}), manifest.get("category_offsets", {}))
        except ValueError as exc:
            raise persistence.IndexIntegrityError(f"{Path(directory) / persistence.MANIFEST}: {exc}") from None
        return index


def _unit_directions(directions, model_id: str) -> np.ndarray:
    d = np.asarray(directions, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3 or len(d) == 0:
        raise ValueError(f"model {model_id!r}: directions must be (V, 3) with V >= 1, got {d.shape}")
    n = np.linalg.norm(d, axis=1, keepdims=True)
    if not np.isfinite(d).all() or (n < 1e-12).any():
        raise ValueError(f"model {model_id!r}: directions must be finite and non-zero")
    return (d / n).astype(np.float32)
