"""Past the exact search's limit the retrieval database searches a faiss HNSW graph: it must answer the
neighbours the exact product answers, offsets included, survive the model file, and small databases must
never load faiss."""
import os
import subprocess
import sys

import numpy as np
import pytest

from eposenet_core.runtime import nearest
from eposenet_core.runtime.appearance import QUERY_OFFSETS_DEG, key_size
from eposenet_core.runtime.retrieval import APPEARANCE, RetrievalDatabase

FRAMES, LIMIT, QUERIES, K = 3000, 1000, 40, 4


def trajectory_keys(t: np.ndarray, dims: int) -> np.ndarray:
    """Keys that vary smoothly along a trajectory parameter t (random Fourier features), as a route's frames do."""
    rng = np.random.default_rng(0)
    frequencies, shifts = rng.normal(0.0, 30.0, dims), rng.uniform(0, 2 * np.pi, dims)
    return np.cos(np.asarray(t)[..., None] * frequencies + shifts)


def all_found(similarity: np.ndarray, exact: np.ndarray) -> float:
    """The fraction of queries whose K neighbours are all the exact K (by similarity: tied frames may swap)."""
    return float(np.mean(np.all(np.isclose(similarity, exact, rtol=0.0, atol=1e-6), axis=1)))


@pytest.fixture(scope="module")
def searches():
    """A database past a lowered limit, queries keyed at every offset with the true frame at one of them,
    and the neighbours of both searches."""
    rng = np.random.default_rng(1)
    dims = key_size(8)
    t = np.sort(rng.uniform(0, 1, FRAMES))
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (FRAMES, 1))
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(nearest, "EXACT_LIMIT", LIMIT)
        database = RetrievalDatabase.build(trajectory_keys(t, dims), np.zeros(FRAMES), rng.normal(size=(FRAMES, 3)),
                                           quats, keys=APPEARANCE)
        loaded = RetrievalDatabase.from_text(database.to_text())
    queries = rng.normal(0.0, 0.7, (QUERIES, len(QUERY_OFFSETS_DEG), dims))  # the other offsets: unlike any frame
    true_offset = rng.integers(0, len(QUERY_OFFSETS_DEG), QUERIES)
    queries[np.arange(QUERIES), true_offset] = trajectory_keys(rng.uniform(0, 1, QUERIES), dims)
    approximate = database.approximate, database.neighbours(queries, K)
    database.reindex(exact_limit=FRAMES)
    return approximate, (database.approximate, database.neighbours(queries, K)), loaded, true_offset, queries


def test_the_graph_answers_the_exact_neighbours_at_their_offsets(searches):
    (graph, (top, similarity, offsets)), (exact, (top_x, similarity_x, offsets_x)), _, true_offset, _ = searches
    assert graph and not exact
    assert all_found(similarity, similarity_x) >= 0.95
    found = top == top_x
    assert found.mean() >= 0.95  # the frames themselves, not only their similarities
    # candidates are rescored exactly: what the graph finds has the exact similarity and winning offset
    assert np.allclose(similarity[found], similarity_x[found], rtol=0.0, atol=1e-6)
    assert np.array_equal(offsets[found], offsets_x[found])
    assert np.array_equal(offsets_x[:, 0], np.asarray(QUERY_OFFSETS_DEG, float)[true_offset])


def test_each_answered_frame_has_the_similarity_and_offset_it_is_answered_with(searches):
    """The graph's candidates map back to frame indices: recomputed from those frames' stored keys, the best
    similarity over the query's offsets and its offset are the ones returned."""
    (_, (top, similarity, offsets)), _, loaded, _, queries = searches
    projected = loaded.project(queries)  # [Q, O, P]
    keys = loaded.descriptors[top].astype(np.float32)  # [Q, K, P]
    per_offset = np.einsum("qop,qkp->qko", projected, keys)
    assert np.allclose(per_offset.max(axis=2), similarity, rtol=0.0, atol=1e-5)
    best = np.asarray(QUERY_OFFSETS_DEG, float)[per_offset.argmax(axis=2)]
    assert np.mean(best == offsets) >= 0.99  # ties between offsets aside
    # the check can fail: the same similarities answered for other frames do not hold
    shuffled = loaded.descriptors[(top + 1) % FRAMES].astype(np.float32)
    assert not np.allclose(np.einsum("qop,qkp->qko", projected, shuffled).max(axis=2), similarity, atol=1e-5)


def test_a_graph_searched_too_narrowly_misses_neighbours(searches, monkeypatch):
    """The check above can fail: four candidates per key (K) from a search four wide, on a graph built two
    wide, miss some of the K for more than a tenth of the queries."""
    _, (_, (_, similarity_x, _)), _, _, queries = searches
    rng = np.random.default_rng(1)
    monkeypatch.setattr(nearest, "EXACT_LIMIT", LIMIT)
    monkeypatch.setattr(nearest, "CANDIDATES", 1)
    monkeypatch.setattr(nearest, "HNSW_SEARCH_BUDGET", 1)
    monkeypatch.setattr(nearest, "HNSW_MIN_BREADTH", 1)
    monkeypatch.setattr(nearest, "HNSW_BUILD_BREADTH", 2)
    t = np.sort(rng.uniform(0, 1, FRAMES))
    narrow = RetrievalDatabase.build(trajectory_keys(t, key_size(8)), np.zeros(FRAMES), rng.normal(size=(FRAMES, 3)),
                                     np.tile([1.0, 0.0, 0.0, 0.0], (FRAMES, 1)), keys=APPEARANCE)
    assert all_found(narrow.neighbours(queries, K)[1], similarity_x) < 0.9


def test_a_database_past_the_limit_is_searched_by_graph_after_loading(searches):
    (_, (top, _, _)), _, loaded, _, queries = searches
    assert loaded.approximate and loaded.describe().startswith(f"retrieval over {FRAMES:,} training frames")
    assert "HNSW" in loaded.describe()
    assert np.array_equal(loaded.neighbours(queries, K)[0][:, 0], top[:, 0])


class GraphThatFindsNothing:
    def search(self, keys, k, params=None):
        return np.zeros((len(keys), k), np.float32), np.full((len(keys), k), -1, np.int64)


def test_queries_the_graph_cannot_answer_fall_back_to_the_exact_search(searches, monkeypatch):
    """When the graph finds fewer than K frames for a query, every frame is compared (from the float16 keys,
    as an approximate database keeps no float32 copy), and the answer is the exact search's."""
    _, (_, (top_x, similarity_x, offsets_x)), loaded, _, queries = searches
    monkeypatch.setattr(loaded.search, "_index", GraphThatFindsNothing())
    assert loaded.search.candidates(loaded.project(queries), K) is None
    top, similarity, offsets = loaded.neighbours(queries, K)
    assert np.allclose(similarity, similarity_x, rtol=0.0, atol=1e-6) and np.array_equal(offsets, offsets_x)
    assert np.mean(top == top_x) >= 0.95  # tied frames aside


def test_a_small_database_never_loads_faiss():
    code = ("import sys, numpy as np\n"
            "from eposenet_core.runtime.retrieval import RetrievalDatabase\n"
            "db = RetrievalDatabase.build(np.eye(4), np.zeros(4), np.zeros((4, 3)), np.tile([1.0, 0, 0, 0], (4, 1)))\n"
            "db.neighbours(np.eye(4), 2)\n"
            "print('faiss' in sys.modules, db.approximate)\n")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True).stdout.split() == ["False", "False"]


def test_a_model_loaded_with_num_threads_limits_the_graph_search_to_them():
    code = ("import faiss, numpy as np\n"
            "from eposenet_core.runtime import nearest\n"
            "from eposenet_core.runtime.retrieval import RetrievalDatabase\n"
            "nearest.EXACT_LIMIT = 8\n"
            "keys = np.random.default_rng(0).normal(size=(32, 6))\n"
            "poses = np.zeros((32, 3)), np.tile([1.0, 0, 0, 0], (32, 1))\n"
            "build = lambda: RetrievalDatabase.build(keys, np.zeros(32), *poses)\n"
            "print(build().approximate, faiss.omp_get_max_threads())\n"
            "nearest.limit_threads(1)\n"
            "print(faiss.omp_get_max_threads())\n"
            "faiss.omp_set_num_threads(3)\n"
            "print(build().approximate, faiss.omp_get_max_threads())\n")
    # OMP_NUM_THREADS=3: without the limit faiss would take three threads, whatever this machine's cores
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "OMP_NUM_THREADS": "3"}).stdout.split()
    assert out == ["True", "3", "1", "True", "1"]
