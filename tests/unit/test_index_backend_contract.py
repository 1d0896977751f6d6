"""The contract every index backend keeps (services.retrieval.backend.IndexBackend), one class run for
each: faiss-flat, the approximate FAISS ones, and Milvus (embedded Milvus Lite and a server process).
A new backend is added to tests/index_backends.py and must pass these as they are."""

from __future__ import annotations

import numpy as np
import pytest

from services.core import plugins
from services.retrieval.backend import IndexBackend, StoredModel, make_backend
from services.retrieval.records import CatalogEntry
from tests.index_backends import BACKENDS, SHARED, backend_config

DIM, MODELS, VIEWS = 32, 60, 12


def _unit(x: np.ndarray) -> np.ndarray:
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


def _models(rng, count: int = MODELS, first: int = 0) -> list[tuple[StoredModel, np.ndarray]]:
    """count models of VIEWS views each: vectors scattered around a centre per model."""
    out = []
    for m in range(first, first + count):
        centre = rng.normal(size=DIM)
        vectors = _unit(centre + 0.6 * rng.normal(size=(VIEWS, DIM)))
        entry = CatalogEntry(f"Cat{m % 5}/m{m}", f"Cat{m % 5}", f"/store/Cat{m % 5}/m{m}.off", 100 + m, VIEWS)
        out.append((StoredModel(entry, _unit(rng.normal(size=(VIEWS, 3)))), vectors))
    return out


def _filled(backend: IndexBackend, models) -> np.ndarray:
    for model, vectors in models:
        backend.add(vectors, model)
    return np.concatenate([v for _, v in models])


@pytest.fixture(params=sorted(BACKENDS))
def kind(request) -> str:
    return request.param


@pytest.fixture
def config(kind, tmp_path, request):
    return backend_config(kind, tmp_path, request)


@pytest.fixture
def new_backend(config):
    made = []

    def make(dim: int = DIM) -> IndexBackend:
        made.append(make_backend(config.backend, dim, config))
        return made[-1]

    yield make
    for b in made:
        getattr(b, "close", lambda: None)()


class TestIndexBackendContract:
    def test_is_a_valid_plugin(self, config):
        cls = plugins.load_class(plugins.INDEX_BACKENDS, config.backend, IndexBackend)
        assert cls.name == config.backend and not cls.contract_violations()

    def test_empty_backend_finds_nothing(self, new_backend):
        scores, ids = new_backend().search(_unit(np.ones((2, DIM))), 4)
        assert ids.shape == scores.shape == (2, 4) and (ids == -1).all()

    def test_each_vector_finds_itself_first_and_scores_are_cosines_best_first(self, new_backend):
        b = new_backend()
        data = _filled(b, _models(np.random.default_rng(0)))
        assert b.ntotal == len(data)
        picks = np.arange(0, len(data), 37)
        scores, ids = b.search(data[picks], 10)
        assert ids.shape == (len(picks), 10)
        assert (ids[:, 0] == picks).mean() >= 0.95
        assert (np.diff(scores, axis=1) <= 1e-5).all()
        exact = np.einsum("qd,qkd->qk", data[picks], data[ids])
        np.testing.assert_allclose(scores, exact, atol=0.03)  # cosines (approximate encodings: nearly)

    def test_recall_of_the_ten_nearest_against_exact_search(self, new_backend):
        rng = np.random.default_rng(1)
        b = new_backend()
        data = _filled(b, _models(rng))
        queries = _unit(data[rng.choice(len(data), 40, replace=False)] + 0.5 * rng.normal(size=(40, DIM)))
        truth = np.argsort(-(queries @ data.T), axis=1)[:, :10]
        _, ids = b.search(queries, 10)
        recall = np.mean([len(set(t) & set(i)) / 10 for t, i in zip(truth, ids, strict=True)])
        assert recall >= 0.9, recall

    def test_scores_give_every_row_its_cosine_in_row_order(self, new_backend):
        """What ranking over all models reads (class pooling, turns): the rows the backend scores
        carry their cosine (an approximate encoding's, nearly), the others -inf, and search()'s
        best rows are scored alike."""
        rng = np.random.default_rng(3)
        b = new_backend()
        assert b.scores(_unit(np.ones((2, DIM)))).shape == (2, 0)
        data = _filled(b, _models(rng, count=8))
        queries = _unit(data[[0, 50]] + 0.3 * rng.normal(size=(2, DIM)))
        dense = b.scores(queries)
        assert dense.shape == (2, len(data)) and dense.dtype == np.float32
        scored = np.isfinite(dense)
        assert scored.mean() >= 0.9 and (dense[~scored] == -np.inf).all()
        np.testing.assert_allclose(dense[scored], (queries @ data.T)[scored], atol=0.03)
        top, ids = b.search(queries, 5)
        np.testing.assert_allclose(dense[np.arange(2)[:, None], ids], top, atol=1e-5)
        with pytest.raises(ValueError, match=b.name):
            b.scores(np.zeros((1, DIM + 1)))

    def test_k_beyond_the_rows_held_pads_with_minus_one(self, new_backend):
        b = new_backend()
        data = _filled(b, _models(np.random.default_rng(2), count=2))
        scores, ids = b.search(data[:1], 50)
        found = ids[0][ids[0] >= 0]
        assert len(found) == len(set(found.tolist())) and set(found.tolist()) <= set(range(len(data)))
        assert (ids[0, len(data) :] == -1).all() and len(found) >= len(data) // 2

    @pytest.mark.parametrize("bad", [np.zeros((2, DIM + 1)), np.zeros((2, DIM, 1)), np.full((1, DIM), np.nan)])
    def test_wrong_shapes_and_values_are_refused_naming_the_backend(self, new_backend, config, bad):
        b = new_backend()
        model = StoredModel(CatalogEntry("C/x", "C", "x.off", None, 2), np.eye(3)[:2])
        with pytest.raises(ValueError, match=config.backend):
            b.add(bad, model)
        with pytest.raises(ValueError, match=config.backend):
            b.search(bad, 1)
        with pytest.raises(ValueError, match="k must be"):
            b.search(np.ones((1, DIM)), 0)
        assert b.ntotal == 0

    def test_saved_and_loaded_it_answers_alike_and_grows(self, new_backend, tmp_path):
        rng = np.random.default_rng(3)
        b = new_backend()
        data = _filled(b, _models(rng))
        before = b.search(data[:5], 8)
        b.save(tmp_path / "vectors.bin")
        again = new_backend()
        again.load(tmp_path / "vectors.bin")
        assert again.ntotal == b.ntotal
        after = again.search(data[:5], 8)
        np.testing.assert_array_equal(after[1][:, 0], before[1][:, 0])
        np.testing.assert_allclose(after[0][:, 0], before[0][:, 0], atol=1e-5)
        grown = _models(rng, count=3, first=MODELS)  # incremental growth: no retraining, no rebuild
        more = _filled(again, grown)
        _, ids = again.search(more, 1)
        assert (ids[:, 0] == np.arange(len(data), len(data) + len(more))).mean() >= 0.9

    def test_what_another_process_adds_is_seen_by_a_shared_backend_only(self, new_backend, kind, tmp_path):
        rng = np.random.default_rng(4)
        first = new_backend()
        _filled(first, _models(rng, count=4))
        first.save(tmp_path / "vectors.bin")
        other = new_backend()  # another replica, opening the same index
        other.load(tmp_path / "vectors.bin")
        assert other.added_elsewhere() == []
        grown = _models(rng, count=2, first=100)
        more = _filled(first, grown)
        seen = other.added_elsewhere()
        if kind not in SHARED:
            assert seen == [] and other.ntotal == 4 * VIEWS
            return
        assert [m.entry for m in seen] == sorted((m.entry for m, _ in grown), key=lambda e: e.model_id)
        for m in seen:
            want = next(g for g, _ in grown if g.entry.model_id == m.entry.model_id)
            np.testing.assert_allclose(m.directions, want.directions, atol=1e-6)
        assert other.ntotal == first.ntotal and other.added_elsewhere() == []
        _, ids = other.search(more, 1)  # its rows, in its own order, are the new views
        order = [g.entry.model_id for g, _ in grown]
        expect = np.concatenate(
            [4 * VIEWS + VIEWS * [m.entry.model_id for m in seen].index(mid) + np.arange(VIEWS) for mid in order]
        )
        assert (ids[:, 0] == expect).mean() >= 0.9
