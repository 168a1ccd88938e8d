"""Which training frames a query's keys are compared with: all of them while an exact numpy product fits the
node's budget, else the candidates a faiss HNSW graph proposes for each query key.

The retrieval database (runtime/retrieval.py) rescores the candidates exactly, over all of the query's
phase offsets, so an approximate search can only miss a neighbour, never misrank one it found. The limit and
the graph's settings come from bench/retrieval_cost.py (docs/retrieval.md, "Large databases").
"""
from __future__ import annotations

import sys
import time
from typing import Optional

import numpy as np

# the exact product at 10k frames costs about a tenth of the default model's forward pass, the node's budget
EXACT_LIMIT = 10_000
HNSW_LINKS = 32           # graph degree (faiss's M)
HNSW_BUILD_BREADTH = 80   # candidate list while inserting (efConstruction)
# candidate list while searching (efSearch): a query frame's budget spread over its keys, at least the minimum.
# One learned key needs about 256 for all of the exact 4 nearest of 100k frames; seven appearance keys
# find them at 64 each (bench/retrieval_cost.py)
HNSW_SEARCH_BUDGET = 256
HNSW_MIN_BREADTH = 64
CANDIDATES = 32           # frames proposed per query key, at least the largest neighbour count
_threads = 0              # faiss's OpenMP threads, set by limit_threads (0: OpenMP's default, every core)


def limit_threads(count: int) -> None:
    """Build and search graphs on ``count`` OpenMP threads (a model loaded with ``num_threads``, the node's
    parameter), so faiss does not take every core of a robot; process-wide, as OpenMP's setting is."""
    global _threads
    _threads = int(count)
    if _threads and "faiss" in sys.modules:  # a graph built before keeps the library loaded
        sys.modules["faiss"].omp_set_num_threads(_threads)


class ExactSearch:
    """Every training frame is a candidate: the similarity is one matrix product."""

    approximate = False
    build_seconds = 0.0
    memory_bytes = 0

    def candidates(self, keys: np.ndarray, k: int) -> None:
        """None: compare with all frames."""
        return None


class HnswSearch:
    """A faiss HNSW graph over the unit-norm keys (inner product), proposing candidates per query key."""

    approximate = True

    def __init__(self, matrix: np.ndarray) -> None:
        try:
            import faiss  # only past EXACT_LIMIT: small databases (and the tests of the rest) never load it
        except ImportError as exc:
            raise ImportError(f"a retrieval database of {len(matrix):,} frames is searched with faiss; install "
                              "faiss-cpu (setup.py lists it)") from exc
        self._faiss = faiss
        if _threads:
            faiss.omp_set_num_threads(_threads)
        start = time.perf_counter()
        self._index = faiss.IndexHNSWFlat(matrix.shape[1], HNSW_LINKS, faiss.METRIC_INNER_PRODUCT)
        self._index.hnsw.efConstruction = HNSW_BUILD_BREADTH
        self._index.add(np.ascontiguousarray(matrix, np.float32))
        self.build_seconds = time.perf_counter() - start

    @property
    def memory_bytes(self) -> int:
        """What the graph holds (its serialised size: a copy, so asked for only when reported)."""
        return int(self._faiss.serialize_index(self._index).nbytes)

    def candidates(self, keys: np.ndarray, k: int) -> Optional[np.ndarray]:
        """Frame indices [B, C] proposed for query keys [B, O, P] (the union over the O offsets, padded with
        -1), or None (compare with all frames) when the graph finds fewer than ``k`` for some query."""
        batch, offsets, dims = keys.shape
        wanted = max(int(k), CANDIDATES)
        # per call, not on the shared index: two threads may search at once
        breadth = self._faiss.SearchParametersHNSW(efSearch=max(wanted, HNSW_MIN_BREADTH,
                                                                HNSW_SEARCH_BUDGET // max(offsets, 1)))
        _, found = self._index.search(np.ascontiguousarray(keys.reshape(-1, dims), np.float32), wanted,
                                      params=breadth)
        rows = [np.unique(row[row >= 0]) for row in found.reshape(batch, offsets * wanted)]
        if not rows or min(len(row) for row in rows) < k:
            return None
        padded = np.full((batch, max(len(row) for row in rows)), -1, np.int64)
        for i, row in enumerate(rows):
            padded[i, :len(row)] = row
        return padded


def search_for(matrix: np.ndarray, exact_limit: Optional[int] = None) -> "ExactSearch | HnswSearch":
    """The search a database of keys [M, P] uses: exact up to ``exact_limit`` frames (default
    :data:`EXACT_LIMIT`), an HNSW graph past it."""
    limit = EXACT_LIMIT if exact_limit is None else exact_limit
    return ExactSearch() if len(matrix) <= limit else HnswSearch(matrix)
