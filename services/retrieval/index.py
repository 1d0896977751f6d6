"""The sketch index: descriptor vectors of every view of every model, on disk and in search.

Directory layout (FORMAT_VERSION 1):
  manifest.json        format and cloudsketch versions, descriptor name + params, backend name
                       and file, view set, camera params, counts, times, sha256 of every other file
  vectors.<backend>    written by the backend plugin (row r = r-th view added)
  views.npy            structured rows: model position, view index, unit view direction (xyz)
  catalog.json         the models: id "<Category>/<stem>", category, source, faces, views
  <descriptor files>   the descriptor's learnt state (galif: vocabulary, idf, params)

Independent of gRPC; one lock guards mutation and search so server threads may share it.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import threading
import uuid
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from services.core import plugins
from services.core.camera import DEFAULT_DISTANCE, Camera

from .backend import IndexBackend
from .class_pooling import ClassPooling, pooled_scores
from .descriptor import Descriptor
from .query_turns import QueryTurns

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
VIEWS = "views.npy"
CATALOG = "catalog.json"
VIEW_DTYPE = np.dtype([("model", "<i4"), ("view", "<i4"), ("direction", "<f4", (3,))])

DESCRIPTOR_GROUP = "cloudsketch.descriptors"
BACKEND_GROUP = "cloudsketch.index_backends"

DescriptorFactory = Callable[[str], Descriptor]
BackendFactory = Callable[[str, int], IndexBackend]


class SketchIndexError(RuntimeError):
    """Base of the index's own errors."""


class IndexIntegrityError(SketchIndexError):
    """An index directory cannot be trusted: a file is missing, unreadable or changed."""


class IndexFormatError(IndexIntegrityError):
    """The manifest's format version is not one this code reads."""


class IndexParamsError(IndexIntegrityError):
    """The index was built with another descriptor or other descriptor parameters."""


@dataclass(frozen=True)
class ModelEntry:
    model_id: str
    category: str
    source: str
    faces: int | None
    views: int

    def to_json(self) -> dict:
        return {"id": self.model_id, "category": self.category, "source": self.source,
                "faces": self.faces, "views": self.views}

    @classmethod
    def from_json(cls, d: dict) -> ModelEntry:
        return cls(model_id=d["id"], category=d["category"], source=d["source"],
                   faces=d.get("faces"), views=int(d["views"]))


@dataclass(frozen=True)
class Hit:
    model_id: str
    category: str
    score: float
    view_index: int
    direction: tuple  # unit vector from the model towards the camera of the matched view
    roll_deg: float = 0.0  # the sketch is the matched view turned counter-clockwise by this (query turns)
    view_score: float | None = None  # the view's own cosine (less a turn's penalty), before class pooling


@dataclass
class ModelDrawings:
    """One model's database drawings, for build_index (drawings may be a lazy sequence)."""
    model_id: str
    category: str
    source: str
    drawings: Sequence[np.ndarray]
    directions: np.ndarray
    faces: int | None = None


def model_id_for(category: str, source: str | os.PathLike) -> str:
    return f"{category}/{Path(source).stem}"


def default_descriptor_factory(name: str, **params) -> Descriptor:
    return plugins.create(DESCRIPTOR_GROUP, name, Descriptor, **params)


def default_backend_factory(name: str, dim: int) -> IndexBackend:
    return plugins.create(BACKEND_GROUP, name, IndexBackend, dim)


class SketchIndex:
    def __init__(self, descriptor: Descriptor, backend: IndexBackend, view_set_name: str,
                 camera_params: dict | None = None, created: str | None = None):
        if backend.dim != descriptor.dim:
            raise ValueError(f"backend {backend.name} has dimension {backend.dim}, "
                             f"descriptor {descriptor.name} gives {descriptor.dim}")
        self.descriptor = descriptor
        self.backend = backend
        self.view_set = str(view_set_name)
        self.camera_params = _json_roundtrip(dict(camera_params or {}))
        self.created = created or _now()
        self._lock = threading.RLock()
        self._models: list[ModelEntry] = []
        self._by_id: dict[str, int] = {}
        self._categories: dict[str, int] = {}
        self._model_category = np.zeros(0, dtype=np.int32)  # model position -> category code
        self._views = np.zeros(0, dtype=VIEW_DTYPE)
        self._category_turns: dict[str, tuple[int, ...]] = {}
        self._category_offsets: dict[str, float] = {}

    @classmethod
    def create(cls, descriptor: Descriptor, backend: IndexBackend, view_set_name: str,
               camera_params: dict | None = None) -> SketchIndex:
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
    def models(self) -> list[ModelEntry]:
        with self._lock:
            return list(self._models)

    @property
    def categories(self) -> list[str]:
        with self._lock:
            return sorted(self._categories)

    def model(self, model_id: str) -> ModelEntry:
        with self._lock:
            if model_id not in self._by_id:
                raise KeyError(f"no model {model_id!r} in the index")
            return self._models[self._by_id[model_id]]

    def info(self) -> dict:
        with self._lock:
            return {"descriptor": self.descriptor.name, "backend": self.backend.name,
                    "view_set": self.view_set, "models": self.model_count, "views": self.view_count,
                    "categories": self.categories, "created": self.created,
                    "category_turns": {c: list(d) for c, d in self._category_turns.items()},
                    "category_offsets": dict(self._category_offsets)}

    def view_camera(self, direction, roll_deg: float = 0.0) -> Camera:
        """The camera a view direction was rendered with (the index's camera params), turned by a
        hit's roll: the camera that sees the model as the sketch shows it."""
        known = {f.name for f in fields(Camera)} - {"eye", "target", "up", "matrix"}
        kw = {k: v for k, v in self.camera_params.items() if k in known}
        distance = self.camera_params.get("distance", DEFAULT_DISTANCE)
        camera = Camera.from_direction(direction, distance=distance, **kw)
        return camera.rolled(roll_deg) if roll_deg else camera

    # --- adding -------------------------------------------------------------------------------
    def add_model(self, model_id: str, category: str, source: str, drawings: Sequence[np.ndarray],
                  directions, faces: int | None = None) -> ModelEntry:
        """Encode one drawing per view direction and append them; returns the catalogue entry."""
        self._check_new(model_id, category)
        if len(drawings) == 0:
            raise ValueError(f"model {model_id!r}: no drawings")
        vectors = np.stack([self.descriptor.compute(d) for d in drawings])  # outside the lock
        return self.add_encoded(model_id, category, source, vectors, directions, faces)

    def add_encoded(self, model_id: str, category: str, source: str, vectors: np.ndarray,
                    directions, faces: int | None = None) -> ModelEntry:
        """Append precomputed (V, dim) descriptor vectors of V view directions (V, 3)."""
        vectors = np.asarray(vectors, dtype=np.float32)
        dirs = _unit_directions(directions, model_id)
        if vectors.ndim != 2 or vectors.shape != (len(dirs), self.backend.dim):
            raise ValueError(f"model {model_id!r}: vectors must be ({len(dirs)}, {self.backend.dim}) "
                             f"for {len(dirs)} directions, got {vectors.shape}")
        with self._lock:
            self._check_new(model_id, category)
            entry = ModelEntry(str(model_id), str(category), str(source),
                               None if faces is None else int(faces), len(dirs))
            self.backend.add(vectors)
            self._append(entry, dirs)
        return entry

    def _check_new(self, model_id: str, category: str) -> None:
        if not isinstance(model_id, str) or not model_id:
            raise ValueError("model_id must be a non-empty string")
        if not isinstance(category, str) or not category:
            raise ValueError(f"model {model_id!r}: category must be a non-empty string")
        if model_id in self._by_id:
            raise ValueError(f"model {model_id!r} is already in the index")

    def _append(self, entry: ModelEntry, dirs: np.ndarray) -> None:
        pos = len(self._models)
        code = self._categories.setdefault(entry.category, len(self._categories))
        rows = np.zeros(len(dirs), dtype=VIEW_DTYPE)
        rows["model"], rows["view"], rows["direction"] = pos, np.arange(len(dirs)), dirs
        self._models.append(entry)
        self._by_id[entry.model_id] = pos
        self._model_category = np.append(self._model_category, np.int32(code))
        self._views = np.concatenate([self._views, rows])

    # --- search -------------------------------------------------------------------------------
    def search(self, sketch: np.ndarray, k: int = 10, category: str | None = None,
               views_per_model: int = 1, pooling: ClassPooling | None = None,
               turns: QueryTurns | None = None) -> list[Hit]:
        """The k best models for a sketch, best first (a model scores its best view's cosine).

        views_per_model > 1 returns up to that many hits (distinct views, best first) per model,
        grouped by model. category restricts to one category (exact, case-sensitive). pooling
        blends each model's score with its category's (services.retrieval.class_pooling); hits
        then carry the blended scores. It has no effect within one category. turns: also search
        the sketch turned (services.retrieval.query_turns); a view's score is its best turn's. The
        index's category turns and offsets (category calibration) always apply.
        """
        self._check_query(k, category, views_per_model)
        turns = self.turns_for(turns)
        if not turns.active:
            return self.search_vector(self.descriptor.compute(sketch), k, category, views_per_model, pooling)
        return self.search_turned(self.turned_vectors(sketch, turns), turns, k, category, views_per_model, pooling)

    def turned_vectors(self, sketch: np.ndarray, turns: QueryTurns, as_drawn: np.ndarray | None = None) -> np.ndarray:
        """(T, dim): the sketch's vector at each of turns.all_degrees; as_drawn: its unturned vector if
        already computed."""
        turned = turns.turned(sketch)
        first = self.descriptor.compute(turned[0]) if as_drawn is None else as_drawn
        return np.stack([first] + [self.descriptor.compute(t) for t in turned[1:]]).astype(np.float32)

    def search_turned(self, vectors: np.ndarray, turns: QueryTurns, k: int = 10, category: str | None = None,
                      views_per_model: int = 1, pooling: ClassPooling | None = None) -> list[Hit]:
        """search with the sketch's vectors already computed, one per turns.all_degrees (in order)."""
        self._check_query(k, category, views_per_model)
        with self._lock:
            if self.backend.ntotal == 0:
                return []
            allowed = self._category_filter(category)
            scores, rows, turn = self._rank_turned(vectors, turns.penalty_table(self._category_names()))
            rolls = np.array([turns.roll_deg(t) for t in range(len(turns.all_degrees))])[turn]
            if pooling is not None and pooling.active and allowed is None:
                return self._pooled_hits(scores, rows, k, views_per_model, pooling, rolls)
            return self._group(scores, rows, allowed, k, views_per_model, rolls)[0]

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
        with self._lock:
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

    def search_vector(self, vector: np.ndarray, k: int = 10, category: str | None = None,
                      views_per_model: int = 1, pooling: ClassPooling | None = None) -> list[Hit]:
        """search by the sketch's vector, by plain cosine: no turns, no category calibration (search
        and search_turned apply those)."""
        self._check_query(k, category, views_per_model)
        q = np.asarray(vector, dtype=np.float32).reshape(1, -1)
        with self._lock:
            allowed = self._category_filter(category)
            total = self.backend.ntotal
            if total == 0:
                return []
            if pooling is not None and pooling.active and allowed is None:
                # Every row is scored: a category's score needs its best models wherever they rank.
                scores, rows = self.backend.search(q, total)
                return self._pooled_hits(scores[0], rows[0], k, views_per_model, pooling)
            # Rows are views, so the top rows may hold few models: widen until k models are whole.
            rows_wanted = min(total, max(256, 8 * k * views_per_model))
            while True:
                scores, rows = self.backend.search(q, rows_wanted)
                hits, found, complete = self._group(scores[0], rows[0], allowed, k, views_per_model)
                if (found >= k and complete) or rows_wanted >= total:
                    return hits
                rows_wanted = min(total, rows_wanted * 4)

    def model_scores(self, vectors: np.ndarray) -> np.ndarray:
        """(V, M): each vector's best cosine over each model's views, the models in catalogue order."""
        q = np.asarray(vectors, dtype=np.float32).reshape(-1, self.descriptor.dim)
        with self._lock:
            out = np.full((len(q), len(self._models)), -np.inf)
            if self.backend.ntotal == 0:
                return out
            scores, rows = self.backend.search(q, self.backend.ntotal)
            for v in range(len(q)):
                keep = rows[v] >= 0
                np.maximum.at(out[v], self._views["model"][rows[v][keep]], scores[v][keep])
            return out

    def _rank_turned(self, vectors: np.ndarray, penalties: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every row scored by its best turn (cosine - penalty), best first: scores, rows, turns.
        penalties: (turns, categories by code); inf where a category is not searched at a turn."""
        total = self.backend.ntotal
        scores, rows = self.backend.search(vectors, total)
        row_category = self._model_category[self._views["model"]]
        dense = np.full((len(vectors), total), -np.inf)
        for t in range(len(vectors)):
            keep = rows[t] >= 0
            dense[t, rows[t][keep]] = scores[t][keep] - penalties[t][row_category[rows[t][keep]]]
        turn = dense.argmax(axis=0)
        best = dense[turn, np.arange(total)]
        order = np.argsort(-best, kind="stable")
        order = order[np.isfinite(best[order])]
        return best[order], order, turn[order]

    def _pooled_hits(self, scores: np.ndarray, rows: np.ndarray, k: int, per_model: int, pooling: ClassPooling,
                     rolls: np.ndarray | None = None) -> list[Hit]:
        """Hits of the k best models by pooled score, from every row ranked best first."""
        keep = rows >= 0
        scores, rows = scores[keep].astype(np.float64), rows[keep]
        rolls = np.zeros(len(rows)) if rolls is None else rolls[keep]
        models = self._views["model"][rows]
        by_model = np.argsort(models, kind="stable")  # each model's rows, still best first
        present, starts = np.unique(models[by_model], return_index=True)
        best = scores[by_model[starts]]  # each model's first row is its best view
        blended = pooled_scores(best, self._model_category[present], pooling)
        class_part = blended - (1.0 - pooling.weight) * best  # weight * the category's score
        hits = []
        for pos in np.argsort(-blended, kind="stable")[:k]:
            m = int(present[pos])
            for i in by_model[starts[pos]:starts[pos] + per_model]:
                if models[i] != m:
                    break
                score = (1.0 - pooling.weight) * float(scores[i]) + float(class_part[pos])
                hits.append(self._hit(int(rows[i]), score, float(rolls[i]), float(scores[i])))
        return hits

    def _check_query(self, k: int, category: str | None, views_per_model: int) -> None:
        if not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"k must be a positive integer, got {k!r}")
        if not isinstance(views_per_model, (int, np.integer)) or views_per_model < 1:
            raise ValueError(f"views_per_model must be a positive integer, got {views_per_model!r}")
        if category:
            self._category_filter(category)

    def _category_filter(self, category: str | None) -> np.ndarray | None:
        """Per model position, True where the model is in `category`; None for no filter."""
        if not category:
            return None
        if category not in self._categories:
            known = ", ".join(sorted(self._categories)) or "none (the index is empty)"
            raise ValueError(f"unknown category {category!r}; known categories: {known}")
        return self._model_category == self._categories[category]

    def _group(self, scores: np.ndarray, rows: np.ndarray, allowed: np.ndarray | None, k: int,
               per_model: int, rolls: np.ndarray | None = None) -> tuple[list[Hit], int, bool]:
        """Hits of the k best models among ranked rows; also how many models, and whether every
        one of them has all the views asked for. rolls: each row's roll (query turns)."""
        keep = rows >= 0
        rolls = np.zeros(len(rows)) if rolls is None else rolls
        scores, rows, rolls = scores[keep], rows[keep], rolls[keep]
        models = self._views["model"][rows]
        if allowed is not None:
            keep = allowed[models]
            scores, rows, models, rolls = scores[keep], rows[keep], models[keep], rolls[keep]
        uniq, first = np.unique(models, return_index=True)
        ranked = uniq[np.argsort(first, kind="stable")][:k]
        hits, complete = [], True
        for m in ranked:
            at = np.flatnonzero(models == m)[:per_model]
            complete &= len(at) >= min(per_model, self._models[m].views)
            hits.extend(self._hit(int(rows[i]), float(scores[i]), float(rolls[i])) for i in at)
        return hits, len(ranked), complete

    def _hit(self, row: int, score: float, roll_deg: float = 0.0, view_score: float | None = None) -> Hit:
        view = self._views[row]
        entry = self._models[int(view["model"])]
        return Hit(entry.model_id, entry.category, score, int(view["view"]),
                   tuple(float(x) for x in view["direction"]), roll_deg, score if view_score is None else view_score)

    # --- persistence ------------------------------------------------------------------------
    @property
    def vectors_file(self) -> str:
        return f"vectors.{self.backend.name}"

    def save(self, directory: str | os.PathLike) -> Path:
        """Write the index into `directory`, replacing a previous index there as a whole.

        Files go to a temporary sibling directory (manifest last) which is then renamed into
        place, so a reader never sees half an index.
        """
        target = Path(directory).absolute()
        if target.exists() and any(target.iterdir()) and not (target / MANIFEST).is_file():
            raise SketchIndexError(f"refusing to replace {target}: it is not an index directory "
                                   f"(no {MANIFEST})")
        target.parent.mkdir(parents=True, exist_ok=True)
        with self._lock:
            tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
            try:
                self._write(tmp)
                _swap_in(tmp, target)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
        return target

    def _write(self, directory: Path) -> None:
        self.backend.save(directory / self.vectors_file)
        np.save(directory / VIEWS, self._views, allow_pickle=False)
        catalog = {"models": [m.to_json() for m in self._models]}
        (directory / CATALOG).write_text(json.dumps(catalog, indent=1))
        self.descriptor.save(directory)
        files = {p.name: _sha256(p) for p in sorted(directory.iterdir()) if p.is_file()}
        manifest = {
            "format_version": FORMAT_VERSION,
            "cloudsketch_version": _package_version(),
            "descriptor": {"name": self.descriptor.name, "params": _json_roundtrip(self.descriptor.params())},
            "backend": {"name": self.backend.name, "dim": self.backend.dim, "file": self.vectors_file},
            "view_set": self.view_set,
            "camera": self.camera_params,
            "models": self.model_count,
            "views": self.view_count,
            "categories": self.categories,
            "category_turns": {c: list(d) for c, d in self._category_turns.items()},
            "category_offsets": self._category_offsets,
            "created": self.created,
            "updated": _now(),
            "files": files,
        }
        (directory / MANIFEST).write_text(json.dumps(manifest, indent=2))

    @classmethod
    def load(cls, directory: str | os.PathLike, descriptor_factory: DescriptorFactory | None = None,
             backend_factory: BackendFactory | None = None) -> SketchIndex:
        """Open a saved index, refusing (IndexIntegrityError and subclasses) one that is missing,
        of an unknown format, changed on disk, or built with other descriptor parameters.

        descriptor_factory(name) gives the descriptor configured as the caller wants to search
        with; backend_factory(name, dim) an empty backend. Both default to the plugins.
        """
        directory = Path(directory)
        manifest = read_manifest(directory)
        verify_files(directory, manifest)
        if descriptor_factory is None:  # by default, the descriptor exactly as the index was built
            params = manifest["descriptor"].get("params", {})
            descriptor_factory = lambda name: default_descriptor_factory(name, **params)  # noqa: E731
        descriptor = _requested_descriptor(directory, manifest, descriptor_factory)
        try:
            descriptor.load(directory)
        except (OSError, ValueError) as exc:
            raise IndexIntegrityError(f"{directory}: descriptor state does not load: {exc}") from exc
        backend_info = manifest["backend"]
        backend = (backend_factory or default_backend_factory)(backend_info["name"], descriptor.dim)
        try:
            backend.load(directory / backend_info["file"])
        except (OSError, RuntimeError, ValueError) as exc:
            raise IndexIntegrityError(f"{directory / backend_info['file']}: does not load: {exc}") from exc
        index = cls(descriptor, backend, manifest["view_set"], manifest.get("camera"),
                    manifest.get("created"))
        index._restore(directory, manifest)
        return index

    def _restore(self, directory: Path, manifest: dict) -> None:
        views = np.load(directory / VIEWS, allow_pickle=False)
        catalog = json.loads((directory / CATALOG).read_text())
        models = [ModelEntry.from_json(m) for m in catalog["models"]]
        if views.dtype != VIEW_DTYPE or len(views) != self.backend.ntotal:
            raise IndexIntegrityError(f"{directory / VIEWS}: {len(views)} rows for "
                                      f"{self.backend.ntotal} vectors (or a wrong layout)")
        owners = views["model"].astype(np.int64)
        in_range = bool(((owners >= 0) & (owners < len(models))).all())
        per_model = np.bincount(owners, minlength=len(models)) if in_range else None
        if (not in_range or len(models) != manifest["models"]
                or any(int(n) != m.views for n, m in zip(per_model, models, strict=True))):
            raise IndexIntegrityError(f"{directory / CATALOG}: models and views disagree with "
                                      f"{VIEWS} or the manifest")
        self._models = models
        self._by_id = {m.model_id: pos for pos, m in enumerate(models)}
        for m in models:
            self._categories.setdefault(m.category, len(self._categories))
        self._model_category = np.array([self._categories[m.category] for m in models], dtype=np.int32)
        self._views = views
        try:
            self.set_category_calibration(manifest.get("category_turns", {}), manifest.get("category_offsets", {}))
        except ValueError as exc:
            raise IndexIntegrityError(f"{directory / MANIFEST}: {exc}") from None


def read_manifest(directory: Path) -> dict:
    path = Path(directory) / MANIFEST
    if not path.is_file():
        raise IndexIntegrityError(f"{path}: missing; {directory} is not a saved index")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise IndexIntegrityError(f"{path}: unreadable: {exc}") from exc
    found = manifest.get("format_version") if isinstance(manifest, dict) else None
    if found != FORMAT_VERSION:
        raise IndexFormatError(f"{path}: index format version {found!r}; this cloudsketch reads version "
                               f"{FORMAT_VERSION}; rebuild the index")
    for key in ("descriptor", "backend", "view_set", "models", "files"):
        if key not in manifest:
            raise IndexIntegrityError(f"{path}: no {key!r} entry")
    return manifest


def verify_files(directory: Path, manifest: dict) -> None:
    """Every file the manifest lists exists and has its recorded sha256."""
    files = manifest["files"]
    for required in (VIEWS, CATALOG, manifest["backend"].get("file", "")):
        if required not in files:
            raise IndexIntegrityError(f"{directory / MANIFEST}: does not list {required!r}")
    for name, digest in files.items():
        path = directory / name
        if Path(name).name != name:
            raise IndexIntegrityError(f"{directory / MANIFEST}: file name {name!r} is not a plain name")
        if not path.is_file():
            raise IndexIntegrityError(f"{path}: listed in {MANIFEST} but missing")
        if _sha256(path) != digest:
            raise IndexIntegrityError(f"{path}: checksum mismatch, the file changed after the index "
                                      "was saved")


def _requested_descriptor(directory: Path, manifest: dict, factory: DescriptorFactory) -> Descriptor:
    built = manifest["descriptor"]
    descriptor = factory(built["name"])
    if descriptor.name != built["name"]:
        raise IndexParamsError(f"{directory / MANIFEST}: index built with descriptor {built['name']!r}, "
                               f"requested {descriptor.name!r}")
    want, have = _json_roundtrip(descriptor.params()), built.get("params", {})
    diff = sorted(k for k in set(want) | set(have) if want.get(k) != have.get(k))
    if diff:
        detail = ", ".join(f"{k}: built {have.get(k)!r}, requested {want.get(k)!r}" for k in diff)
        raise IndexParamsError(f"{directory / MANIFEST}: descriptor {built['name']} parameters differ "
                               f"({detail})")
    return descriptor


def uses_local_features(descriptor: Descriptor) -> bool:
    """Descriptors that learn from local features (galif-bof) are built in two stages, so each
    drawing's features are computed once (in parallel workers, kept compact until the fit)."""
    return all(hasattr(descriptor, a) for a in ("local_features", "fit_from_features", "encode_many"))


def descriptor_input(descriptor: Descriptor, drawing: np.ndarray):
    """What the fit needs of one database drawing: its compact local features, or the drawing."""
    if uses_local_features(descriptor):
        return getattr(descriptor, "compact", lambda f: f)(descriptor.local_features(drawing))
    return drawing


def fit_and_index(descriptor: Descriptor, backend: IndexBackend, models: Sequence[ModelDrawings],
                  inputs: Sequence[Sequence], view_set_name: str, camera_params: dict | None = None) -> SketchIndex:
    """Fit the descriptor on every model's descriptor_input()s (one list per model), then index them."""
    if not models:
        raise ValueError("build_index: no models")
    index = SketchIndex.create(descriptor, backend, view_set_name, camera_params)
    flat = [x for per_model in inputs for x in per_model]
    # A descriptor that learns from the database's labels gets each drawing's category and model.
    labels = {"categories": [m.category for m, data in zip(models, inputs, strict=True) for _ in data],
              "model_ids": [m.model_id for m, data in zip(models, inputs, strict=True) for _ in data]} \
        if getattr(descriptor, "uses_labels", False) else {}
    if uses_local_features(descriptor):
        descriptor.fit_from_features(flat, **labels)
        encode = descriptor.encode_many
    else:
        descriptor.fit(flat, **labels)
        encode = lambda drawings: np.stack([descriptor.compute(d) for d in drawings])  # noqa: E731
    for m, data in zip(models, inputs, strict=True):
        index.add_encoded(m.model_id, m.category, m.source, encode(data), m.directions, m.faces)
    return index


def build_index(descriptor: Descriptor, backend: IndexBackend, models: Iterable[ModelDrawings],
                view_set_name: str, camera_params: dict | None = None, workers: int = 1) -> SketchIndex:
    """Fit the descriptor on all drawings of `models` (in memory), then index them."""
    models = list(models)
    with ThreadPoolExecutor(max(1, workers)) as pool:  # FFTs and OpenCV release the GIL
        inputs = [list(pool.map(lambda d: descriptor_input(descriptor, d), m.drawings)) for m in models]
    return fit_and_index(descriptor, backend, models, inputs, view_set_name, camera_params)


def _unit_directions(directions, model_id: str) -> np.ndarray:
    d = np.asarray(directions, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3 or len(d) == 0:
        raise ValueError(f"model {model_id!r}: directions must be (V, 3) with V >= 1, got {d.shape}")
    n = np.linalg.norm(d, axis=1, keepdims=True)
    if not np.isfinite(d).all() or (n < 1e-12).any():
        raise ValueError(f"model {model_id!r}: directions must be finite and non-zero")
    return (d / n).astype(np.float32)


def _swap_in(tmp: Path, target: Path) -> None:
    if not target.exists():
        os.replace(tmp, target)
        return
    old = target.with_name(f".{target.name}.old-{uuid.uuid4().hex[:8]}")
    os.replace(target, old)
    os.replace(tmp, target)
    shutil.rmtree(old, ignore_errors=True)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _json_roundtrip(obj):
    return json.loads(json.dumps(obj))


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _package_version() -> str:
    try:
        return version("cloudsketch")
    except PackageNotFoundError:
        return "unknown"
