"""Benchmark: what retrieval costs per frame and in memory for 1k, 10k and 100k training frames.

For each kind of key: appearance keys (the export default: 432-value
roll-canonical thumbnails, cut to the stored 128 principal directions; each
query is keyed from its 225 px crop at every search offset) and learned keys
(random descriptors of the default model's width, N=8, width 1: 64 fields x 9
invariant coefficients = 576 dimensions, whitened and cut to 128). Per
database size: the time of one frame's refinement (keying, projection,
similarity to every frame, top-K, fusion) at batch 1,
as a median over repeated calls, beside the bare batch-1 forward of an
untrained exported N=8 model (default kernels) at 225 px in onnxruntime, measured in the same
run (the ratio is what the node pays on top of inference); the database's size
in the model file and in memory. Past 1k frames each size is searched both
ways: the exact product and the faiss HNSW graph that databases past
``nearest.EXACT_LIMIT`` use (its build time is what the node spends loading the
model), with the graph's recall of the exact 4 nearest frames for queries on
the training trajectory (keys here vary smoothly along a random route, as a
recording's frames do; appearance queries hold the true key at one of their
offsets).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_md import command_line, machine, write_section  # noqa: E402

from eposenet_core.models.epose_net import EPoseNet, ModelConfig  # noqa: E402
from eposenet_core.training.trainer import default_kernels  # noqa: E402
from eposenet_core.runtime.model_files import model_state, save_onnx  # noqa: E402
from eposenet_core.runtime.loader import load_pose_model  # noqa: E402
from eposenet_core.runtime.vocabulary import Prediction  # noqa: E402
from eposenet_core.runtime.appearance import QUERY_OFFSETS_DEG, THUMBNAIL_SIDE, key_size  # noqa: E402
from eposenet_core.runtime.retrieval import APPEARANCE, KEY_KINDS, LEARNED, Fusion, RetrievalDatabase  # noqa: E402
from eposenet_core.runtime import nearest  # noqa: E402

DIMS = {LEARNED: 576, APPEARANCE: key_size(THUMBNAIL_SIDE)}
SIZES = (1_000, 10_000, 100_000)
RECALL_QUERIES = 200


def median_ms(call, runs: int) -> float:
    call()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def forward_ms(runs: int) -> float:
    """Batch-1 forward of the exported default N=8 model (default width and kernels) at 225 px in onnxruntime."""
    torch.manual_seed(0)
    config = ModelConfig(group_order=8, width=1.0, head="equivariant", kernels=default_kernels(8))
    payload = {"model_config": config.to_dict(), "model": model_state(EPoseNet(config)),
               "preprocessing": {"image_size": 256, "crop_size": 225}}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "model.onnx"
        save_onnx(payload, path)
        model = load_pose_model(path, num_threads=1)
        x = np.random.default_rng(0).random((1, 3, 225, 225), dtype=np.float32)
        return median_ms(lambda: model.run(x), runs)


def route_keys(rng: np.random.Generator, t: np.ndarray, dims: int) -> np.ndarray:
    """Keys varying smoothly along a route parameter t in [0, 1] (random Fourier features) plus noise."""
    features = np.random.default_rng(7)
    frequencies, shifts = features.normal(0.0, 30.0, dims), features.uniform(0, 2 * np.pi, dims)
    return (np.cos(t[:, None] * frequencies + shifts) + rng.normal(0.0, 0.1, (len(t), dims))).astype(np.float32)


def recall_queries(rng: np.random.Generator, database: RetrievalDatabase, dims: int) -> np.ndarray:
    """Raw query keys [Q, O, D] of new points on the route, at a random one of the database's offsets."""
    offsets = len(database.query_offsets_deg)
    queries = rng.normal(0.0, 0.7, (RECALL_QUERIES, offsets, dims)).astype(np.float32)
    queries[np.arange(RECALL_QUERIES), rng.integers(0, offsets, RECALL_QUERIES)] = route_keys(
        rng, rng.uniform(0, 1, RECALL_QUERIES), dims)
    return queries


def faiss_threads() -> int:
    import faiss

    return faiss.omp_get_max_threads()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=50)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    forward = forward_ms(args.runs)
    crop = rng.random((1, 3, 225, 225), dtype=np.float32)
    rows = []
    for keys in KEY_KINDS:
        for size in SIZES:
            quats = rng.normal(size=(size, 4))
            database = RetrievalDatabase.build(route_keys(rng, rng.uniform(0, 1, size), DIMS[keys]),
                                               rng.uniform(-np.pi, np.pi, size), rng.normal(size=(size, 3)),
                                               quats / np.linalg.norm(quats, axis=1, keepdims=True), keys=keys)
            # the two rules export fits for an equivariant head (runtime/retrieval.py: rolled_fusion)
            database.fusion, database.rolled_fusion = Fusion(4, 0.5, 0.5), Fusion(8, 0.6, 0.8, 0.02)
            queries = recall_queries(rng, database, DIMS[keys])
            database.reindex(exact_limit=size)
            exact = database.neighbours(queries, 4)[1]  # the similarities of the exact 4 nearest
            for limit in (size, 0) if size > SIZES[0] else (size,):
                database.reindex(exact_limit=limit)
                search = "HNSW" if database.approximate else "exact"
                chosen = " (used)" if database.approximate == (size > nearest.EXACT_LIMIT) else ""
                recall = (np.mean(np.isclose(database.neighbours(queries, 4)[1], exact, rtol=0.0, atol=1e-6))
                          if database.approximate else 1.0)
                descriptor, phase = rng.normal(size=(1, DIMS[LEARNED])).astype(np.float32), np.zeros(1)
                regression = Prediction(np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0, 0.0]]))
                refine = median_ms(lambda: database.refine(
                    regression, database.query_keys(descriptor, phase, crop), phase), args.runs)
                stored = len(database.to_text()) * 3 / 4  # base64 text back to bytes
                build = f"{database.search.build_seconds:.1f}" if database.approximate else "-"
                rows.append(f"| {keys} | {size:,} | {search}{chosen} | {refine:.2f} | {refine / forward:.3f} | "
                            f"{recall:.3f} | {build} | {stored / 2**20:.1f} | {database.memory_bytes / 2**20:.1f} |")
                print(rows[-1], flush=True)
    table = "\n".join(["| keys | training frames | search | refinement per frame [ms] | refinement / forward | "
                       "recall of the 4 nearest | graph build [s] | in the model file [MiB] | in memory [MiB] |",
                       "|---|---|---|---|---|---|---|---|---|", *rows])
    body = "\n".join([
        "## Retrieval cost (`bench/retrieval_cost.py`)", "", f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"Batch-1 forward of the exported N=8 width-1 model at 225 px in onnxruntime (1 thread), the same run: "
        f"{forward:.1f} ms. Keys cut to 128 dimensions, float16 in the file; appearance "
        f"queries keyed at {len(QUERY_OFFSETS_DEG)} offsets from a 225 px crop; 4 neighbours fused, and 8 by the "
        "rule of rolled queries (both rules' poses are computed for every frame, one search of 8 serving both). "
        "Medians over "
        f"repeated calls. Databases past {nearest.EXACT_LIMIT:,} frames are searched by the HNSW graph (used); "
        f"its settings: {nearest.HNSW_LINKS} links, build breadth {nearest.HNSW_BUILD_BREADTH}, search breadth "
        f"{nearest.HNSW_SEARCH_BUDGET} per query frame over its keys (at least {nearest.HNSW_MIN_BREADTH} each), "
        f"{nearest.CANDIDATES} candidates per query key rescored exactly; faiss threads: {faiss_threads()}. "
        f"Exact search in memory: a float32 copy of the keys; HNSW: the graph with its own float32 copy. Recall "
        f"of the exact 4 nearest over {RECALL_QUERIES} queries.", "", table])
    print(body)
    write_section("retrieval_cost", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
