"""Benchmark: what retrieval costs per frame and in memory for 1k, 10k and 100k training frames.

For each kind of key: appearance keys (the export default: 432-value
roll-canonical thumbnails, cut to the stored 128 principal directions; each
query is keyed from its 225 px crop at every search offset) and learned keys
(random descriptors of the default model's width, N=8, width 1: 64 fields x 9
invariant coefficients = 576 dimensions, whitened and cut to 128). Per
database size: the time of one frame's refinement (keying, projection,
similarity to every frame, top-K, fusion) at batch 1,
as a median over repeated calls, beside the bare batch-1 forward of an
untrained exported N=8 model at 225 px in onnxruntime, measured in the same
run (the ratio is what the node pays on top of inference); the database's size
in the model file and in memory.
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
from eposenet_core.runtime.model_files import model_state, save_onnx  # noqa: E402
from eposenet_core.runtime.loader import load_pose_model  # noqa: E402
from eposenet_core.runtime.vocabulary import Prediction  # noqa: E402
from eposenet_core.runtime.appearance import QUERY_OFFSETS_DEG, canonical_thumbnails  # noqa: E402
from eposenet_core.runtime.retrieval import APPEARANCE, KEY_KINDS, LEARNED, Fusion, RetrievalDatabase  # noqa: E402

DIMS = {LEARNED: 576}
SIZES = (1_000, 10_000, 100_000)


def median_ms(call, runs: int) -> float:
    call()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def forward_ms(runs: int) -> float:
    """Batch-1 forward of the exported default-width N=8 model at 225 px in onnxruntime."""
    torch.manual_seed(0)
    config = ModelConfig(group_order=8, width=1.0, head="equivariant")
    payload = {"model_config": config.to_dict(), "model": model_state(EPoseNet(config)),
               "preprocessing": {"image_size": 256, "crop_size": 225}}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "model.onnx"
        save_onnx(payload, path)
        model = load_pose_model(path, num_threads=1)
        x = np.random.default_rng(0).random((1, 3, 225, 225), dtype=np.float32)
        return median_ms(lambda: model.run(x), runs)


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
            if keys == APPEARANCE:
                images = rng.random((size, 3, 8, 8), dtype=np.float32).repeat(6, axis=2).repeat(6, axis=3)
                raw = np.concatenate([canonical_thumbnails(images[i:i + 1000], np.zeros(len(images[i:i + 1000])))
                                      [:, 0] for i in range(0, size, 1000)])
            else:
                raw = rng.normal(size=(size, DIMS[LEARNED])).astype(np.float32)
            quats = rng.normal(size=(size, 4))
            database = RetrievalDatabase.build(raw, rng.uniform(-np.pi, np.pi, size), rng.normal(size=(size, 3)),
                                               quats / np.linalg.norm(quats, axis=1, keepdims=True), keys=keys)
            database.fusion = Fusion(4, 0.5, 0.5)
            descriptor, phase = rng.normal(size=(1, DIMS[LEARNED])).astype(np.float32), np.zeros(1)
            regression = Prediction(np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0, 0.0]]))
            refine = median_ms(lambda: database.refine(regression, database.query_keys(descriptor, phase, crop),
                                                       phase), args.runs)
            stored = len(database.to_text()) * 3 / 4  # base64 text back to bytes
            memory = database.memory_bytes
            rows.append(f"| {keys} | {size:,} | {refine:.2f} | {refine / forward:.3f} | {stored / 2**20:.1f} | "
                        f"{memory / 2**20:.1f} |")
    table = "\n".join(["| keys | training frames | refinement per frame [ms] | refinement / forward | in the model "
                       "file [MiB] | in memory [MiB] |", "|---|---|---|---|---|---|", *rows])
    body = "\n".join([
        "## Retrieval cost (`bench/retrieval_cost.py`)", "", f"Machine: {machine()}  ",
        f"Command: `{command_line()}`  ",
        f"Batch-1 forward of the exported N=8 width-1 model at 225 px in onnxruntime (1 thread), the same run: "
        f"{forward:.1f} ms. Keys cut to 128 dimensions, float16 in the file, float32 in memory; appearance "
        f"queries keyed at {len(QUERY_OFFSETS_DEG)} offsets from a 225 px crop; 4 neighbours fused. Medians over "
        "repeated calls.", "", table])
    print(body)
    write_section("retrieval_cost", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
