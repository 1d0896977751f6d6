"""The views in a Milvus collection (pymilvus), shared by every retrieval replica that opens the index.

Each row is one view: its vector, and what the catalogue needs of it (model id, category, mesh
file, faces, the model's view count, the view's index, direction and roll), so that any process can
rebuild the catalogue from the collection alone. A replica keeps, in its own row order, the primary
keys of the views it knows; AddModels through any replica writes the rows, and every replica, before
it searches, asks the collection for views it does not know (added_elsewhere: a count, and only when
it changed, the new models' rows) and appends them to its catalogue, a model only once all its views
are visible. Primary keys derive from the model id and view index, so every replica names a view
alike. The index directory saves this process's row order and where the collection is; the learnt
descriptor (vocabulary, network) and the category calibration stay in the index directory, which
replicas share read-only (they change only with a rebuild or `index calibrate`).

With no URI configured the collection lives in Milvus Lite (in-process, a local data directory;
one process at a time); a Milvus server (standalone or cluster) serves many. Search is by inner
product over L2-normalised vectors through Milvus' own index ([milvus] index_type and parameters).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import uuid
from pathlib import Path

import numpy as np

from services.core.errors import Unavailable

from .backend import IndexBackend, StoredModel, checked_k, checked_matrix, empty_result
from .backend_config import MilvusConfig, pq_sub_quantisers
from .records import CatalogEntry

MAX_TOPK = 16384  # a Milvus search returns at most this many rows (and a query as many)
VIEW_BITS = 12  # a primary key: 48 bits of the model id's hash, then the view index
MAX_VIEWS = 1 << VIEW_BITS
KEY_END = 1 << (48 + VIEW_BITS)  # every key is below
# pymilvus pings an idle connection every 10 s; a gRPC server's default policy (Milvus Lite's) takes
# that for abuse and closes it (GOAWAY "too_many_pings"). Every 6 minutes it accepts.
KEEPALIVE = {"grpc.keepalive_time_ms": 360_000}
CATALOG_FIELDS = ["pk", "model_id", "category", "source", "faces", "views", "view", "dx", "dy", "dz", "roll"]


def view_key(model_id: str, view: int) -> int:
    digest = hashlib.blake2b(model_id.encode(), digest_size=6).digest()
    return (int.from_bytes(digest, "big") << VIEW_BITS) | int(view)


def lite_default(collection: str) -> str:
    """Where a collection lives in Milvus Lite when no URI is configured."""
    base = Path(os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share")
    return str(base / "cloudsketch" / "milvus" / f"{collection}.db")


class MilvusBackend(IndexBackend):
    name = "milvus"

    def __init__(self, dim: int, config=None):
        super().__init__(dim, config)
        if self.dim < 2:
            raise ValueError(f"{self.name}: dimension must be >= 2 (a Milvus vector field), got {self.dim}")
        self.settings: MilvusConfig = self.resolved_config(config).milvus
        self.collection = self.settings.collection
        self.uri = self.settings.uri
        self._client = None
        self._pks: list[int] = []  # this process's row order
        self._models: set[str] = set()
        self._lookup: tuple[np.ndarray, np.ndarray] | None = None  # sorted pks, their rows

    # --- connection ---------------------------------------------------------------------------
    def _connect(self):
        if self._client is None:
            from pymilvus import MilvusClient

            if not self.collection:
                self.collection = f"cloudsketch_{uuid.uuid4().hex[:12]}"
            if not self.uri:
                self.uri = lite_default(self.collection)
            if "://" not in self.uri:
                self.uri = str(Path(self.uri).absolute())
                Path(self.uri).parent.mkdir(parents=True, exist_ok=True)
            kw = {"db_name": self.settings.db_name} if self.settings.db_name else {}
            self._client = MilvusClient(
                uri=self.uri,
                token=self.settings.credentials(),
                timeout=self.settings.timeout_s,
                grpc_options=KEEPALIVE,
                **kw,
            )
        return self._client

    def _create_collection(self) -> None:
        from pymilvus import DataType, MilvusClient

        client = self._connect()
        if client.has_collection(self.collection):
            held = self._count()
            if held and not self._pks:
                raise ValueError(
                    f"{self.name}: collection {self.collection!r} at {self.uri} already holds {held} views of "
                    "another index; configure another [milvus] collection (or drop that one)"
                )
            return
        schema = MilvusClient.create_schema(auto_id=False, enable_dynamic_field=False)
        schema.add_field("pk", DataType.INT64, is_primary=True)
        schema.add_field("vector", DataType.FLOAT_VECTOR, dim=self.dim)
        schema.add_field("model_id", DataType.VARCHAR, max_length=1024)
        schema.add_field("category", DataType.VARCHAR, max_length=512)
        schema.add_field("source", DataType.VARCHAR, max_length=4096)
        for name, kind in (("faces", DataType.INT64), ("views", DataType.INT32), ("view", DataType.INT32)):
            schema.add_field(name, kind)
        for name in ("dx", "dy", "dz", "roll"):
            schema.add_field(name, DataType.FLOAT)
        params = client.prepare_index_params()
        params.add_index(
            field_name="vector", index_type=self.settings.index_type, metric_type="IP", params=self._build_params()
        )
        client.create_collection(self.collection, schema=schema, index_params=params, consistency_level="Strong")

    def _build_params(self) -> dict:
        s, kind = self.settings, self.settings.index_type.upper()
        if kind == "HNSW":
            return {"M": s.hnsw_m, "efConstruction": s.ef_construction}
        if kind in ("IVF_FLAT", "IVF_SQ8"):
            return {"nlist": s.nlist}
        if kind == "IVF_PQ":
            return {"nlist": s.nlist, "m": pq_sub_quantisers(self.dim, s.pq_m), "nbits": 8}
        return {}

    def _search_params(self, k: int) -> dict:
        kind = self.settings.index_type.upper()
        if kind == "HNSW":
            return {"metric_type": "IP", "params": {"ef": max(self.settings.ef, k)}}  # Milvus wants ef >= k
        if kind.startswith("IVF"):
            return {"metric_type": "IP", "params": {"nprobe": self.settings.nprobe}}
        return {"metric_type": "IP", "params": {}}

    def _count(self) -> int:
        rows = self._connect().query(
            self.collection, output_fields=["count(*)"], consistency_level=self.settings.consistency
        )
        return int(rows[0]["count(*)"])

    # --- the interface ------------------------------------------------------------------------
    @property
    def ntotal(self) -> int:
        return len(self._pks)

    def add(self, vectors: np.ndarray, model: StoredModel | None = None) -> None:
        v = checked_matrix(vectors, self.dim, "vectors", self.name)
        if model is None:
            raise ValueError(f"{self.name}: add() needs the model the vectors belong to (a shared catalogue)")
        e, dirs = model.entry, np.asarray(model.directions, dtype=np.float32)
        if len(dirs) != len(v) or len(v) > MAX_VIEWS:
            raise ValueError(
                f"{self.name}: {e.model_id}: {len(v)} vectors for {len(dirs)} directions (at most {MAX_VIEWS})"
            )
        if e.model_id in self._models:
            raise ValueError(f"{self.name}: {e.model_id!r} is already in collection {self.collection!r}")
        keys = [view_key(e.model_id, i) for i in range(len(v))]
        rows = [
            {
                "pk": keys[i],
                "vector": v[i].tolist(),
                "model_id": e.model_id,
                "category": e.category,
                "source": e.source,
                "faces": -1 if e.faces is None else int(e.faces),
                "views": len(v),
                "view": i,
                "dx": float(dirs[i, 0]),
                "dy": float(dirs[i, 1]),
                "dz": float(dirs[i, 2]),
                "roll": 0.0,
            }
            for i in range(len(v))
        ]
        with _unavailable(self):
            self._create_collection()
            self._connect().upsert(self.collection, rows)  # the same model twice (a race): its rows once
        self._register(e.model_id, keys)

    def search(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        k = checked_k(k, self.name)
        q = checked_matrix(queries, self.dim, "queries", self.name)
        scores, ids = empty_result(len(q), k)
        if not self._pks:
            return scores, ids
        limit = min(k, MAX_TOPK, len(self._pks))
        with _unavailable(self):
            found = self._connect().search(
                self.collection,
                data=q.tolist(),
                limit=limit,
                output_fields=["view"],
                search_params=self._search_params(limit),
                consistency_level=self.settings.consistency,
            )
        sorted_pks, rows_of = self._sorted()
        for i, hits in enumerate(found):
            # Hit.id: the key whatever the server calls it (a 2.3 server names no primary field: "id")
            pks = np.array([h.id for h in hits], dtype=np.int64)
            dist = np.array([h["distance"] for h in hits], dtype=np.float32)
            at = np.clip(np.searchsorted(sorted_pks, pks), 0, len(sorted_pks) - 1)
            known = sorted_pks[at] == pks  # views added elsewhere since the last catch-up wait for it
            n = int(known.sum())
            scores[i, :n], ids[i, :n] = dist[known], rows_of[at[known]]
        return scores, ids

    def added_elsewhere(self) -> list[StoredModel]:
        with _unavailable(self):
            return self._added_elsewhere()

    def _added_elsewhere(self) -> list[StoredModel]:
        if self._client is None and not self._pks:
            return []  # nothing built or loaded yet
        if self._count() == len(self._pks):
            return []
        client = self._connect()
        # At the count's consistency: the rows it counted are visible to these queries too.
        level = self.settings.consistency
        listed = _all_rows(client, self.collection, "view == 0", ["model_id"], level)
        new = sorted({r["model_id"] for r in listed} - self._models)
        out = []
        for start in range(0, len(new), 64):
            batch = new[start : start + 64]
            rows = _all_rows(client, self.collection, f"model_id in {json.dumps(batch)}", CATALOG_FIELDS, level)
            by_model: dict[str, list[dict]] = {}
            for r in rows:
                by_model.setdefault(r["model_id"], []).append(r)
            for model_id in batch:
                views = sorted(by_model.get(model_id, []), key=lambda r: r["view"])
                if not views or len(views) != views[0]["views"]:
                    continue  # still being written: caught up with next time
                first = views[0]
                faces = None if first["faces"] < 0 else int(first["faces"])
                entry = CatalogEntry(model_id, first["category"], first["source"], faces, len(views))
                dirs = np.array([[r["dx"], r["dy"], r["dz"]] for r in views], dtype=np.float32)
                out.append((StoredModel(entry, dirs), [int(r["pk"]) for r in views]))
        for model, keys in out:  # only once every query answered: the index appends them all
            self._register(model.entry.model_id, keys)
        return [model for model, _ in out]

    def save(self, path: Path) -> None:
        with _unavailable(self):
            self._create_collection()
            # Sealed (rows still unflushed are scanned one by one); the server indexes sealed segments
            # afterwards, which is not waited for: searches right after a large build are slower.
            self._connect().flush(self.collection)
        where = {"uri": self.uri, "collection": self.collection, "dim": self.dim}
        buffer = io.BytesIO()
        np.savez(buffer, pks=np.array(self._pks, dtype=np.int64), where=np.array(json.dumps(where)))
        Path(path).write_bytes(buffer.getvalue())

    def load(self, path: Path) -> None:
        with np.load(Path(path), allow_pickle=False) as saved:
            pks, where = saved["pks"], json.loads(str(saved["where"]))
        if int(where["dim"]) != self.dim:
            raise ValueError(f"{self.name}: {path} names {where['dim']}-d vectors, expected {self.dim}")
        self.collection = self.settings.collection or where["collection"]
        self.uri = self.settings.uri or where["uri"]
        with _unavailable(self):
            self._load_rows(pks)

    def _load_rows(self, pks: np.ndarray) -> None:
        client = self._connect()
        if not client.has_collection(self.collection):
            raise ValueError(f"{self.name}: no collection {self.collection!r} at {self.uri}")
        client.load_collection(self.collection)  # searchable (a restarted Milvus holds it released)
        held = self._count()
        if held < len(pks):
            raise ValueError(
                f"{self.name}: collection {self.collection!r} at {self.uri} holds {held} views, the index {len(pks)}"
            )
        rows = _rows_by_key(client, self.collection, pks)
        self._pks, self._models, self._lookup = [], set(), None
        for model_id, keys in rows:
            self._register(model_id, keys)

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    # --- rows ---------------------------------------------------------------------------------
    def _register(self, model_id: str, keys: list[int]) -> None:
        self._pks.extend(keys)
        self._models.add(model_id)
        self._lookup = None

    def _sorted(self) -> tuple[np.ndarray, np.ndarray]:
        if self._lookup is None:
            pks = np.array(self._pks, dtype=np.int64)
            order = np.argsort(pks, kind="stable")
            self._lookup = (pks[order], order.astype(np.int64))
        return self._lookup


@contextlib.contextmanager
def _unavailable(backend: MilvusBackend):
    """Milvus' own errors (a server down, a timeout) as UNAVAILABLE, naming where it is."""
    from pymilvus.exceptions import MilvusException

    try:
        yield
    except MilvusException as exc:
        raise Unavailable(f"milvus at {backend.uri} ({backend.collection}): {exc}") from exc


def _all_rows(
    client, collection: str, expr: str, fields: list[str], consistency: str, lo: int = 0, hi: int = KEY_END
) -> list[dict]:
    """Every row matching expr with a key in [lo, hi): one query while they are fewer than a query
    returns, else each half of the key range (keys are hashes, spread evenly)."""
    rows = client.query(
        collection,
        filter=f"({expr}) and pk >= {lo} and pk < {hi}",
        output_fields=fields,
        limit=MAX_TOPK,
        consistency_level=consistency,
    )
    if len(rows) < MAX_TOPK or hi - lo <= 1:
        return rows
    mid = (lo + hi) // 2
    return _all_rows(client, collection, expr, fields, consistency, lo, mid) + _all_rows(
        client, collection, expr, fields, consistency, mid, hi
    )


def _rows_by_key(client, collection: str, pks: np.ndarray) -> list[tuple[str, list[int]]]:
    """The saved row order as (model id, its keys) runs, each key checked to be in the collection."""
    order: list[tuple[str, list[int]]] = []
    for start in range(0, len(pks), 4096):
        chunk = [int(p) for p in pks[start : start + 4096]]
        got = {int(r["pk"]): r["model_id"] for r in client.query(collection, ids=chunk, output_fields=["model_id"])}
        missing = [p for p in chunk if p not in got]
        if missing:
            raise ValueError(f"milvus: collection {collection!r} lacks {len(missing)} of the index's views")
        for p in chunk:
            if order and order[-1][0] == got[p]:
                order[-1][1].append(p)
            else:
                order.append((got[p], [p]))
    return order
