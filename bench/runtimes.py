"""What the speed benchmarks share: the dense model as onnxruntime, TorchScript and eager callables,
and a CPU-bound neighbour process (a robot's CPU is never idle)."""
from __future__ import annotations

import contextlib
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Callable, Dict

import numpy as np
import torch

from eposenet_core.runtime.model_files import export_onnx_graph

# A neighbour that keeps one core busy with numpy work until it is killed.
BUSY_LOOP = "import numpy as np\na = np.random.rand(256, 256)\nwhile True:\n    a = np.tanh(a @ a)\n"


def onnx_callable(dense: torch.nn.Module, side: int, threads: int) -> Callable[[np.ndarray], object]:
    """The dense model exported to ONNX (as eposenet-export does) in an onnxruntime session."""
    import onnxruntime as ort

    path = Path(tempfile.mkdtemp()) / "model.onnx"
    export_onnx_graph(dense, side, path)
    options = ort.SessionOptions()
    options.intra_op_num_threads, options.inter_op_num_threads = threads, 1
    # as the node configures it: no spinning threads stealing the next runtime's cycles in the interleaving
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    return lambda x: session.run(None, {"image": x})


def runtime_callables(dense: torch.nn.Module, side: int, threads: int) -> Dict[str, Callable[[np.ndarray], object]]:
    """onnxruntime, TorchScript and eager torch forward passes of one dense model, numpy in."""
    scripted = torch.jit.script(dense)

    def torch_call(module):
        def call(x):
            with torch.no_grad():
                return module(torch.from_numpy(x))
        return call

    return {"onnxruntime": onnx_callable(dense, side, threads), "TorchScript": torch_call(scripted),
            "eager torch": torch_call(dense)}


@contextlib.contextmanager
def cpu_neighbour(processes: int = 1):
    """Run ``processes`` CPU-bound neighbour processes for the duration of the block."""
    procs = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP], env={"OMP_NUM_THREADS": "1",
                                                                      "OPENBLAS_NUM_THREADS": "1"})
             for _ in range(processes)]
    try:
        yield
    finally:
        for proc in procs:
            proc.kill()
            proc.wait()
