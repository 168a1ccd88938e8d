"""The process-wide CPU thread pools a frame passes through, bounded together by a model's ``num_threads``.

Besides the inference runtime's own threads (onnxruntime's or torch's, set where the model is built), a frame
uses OpenCV's pool while it is resized (runtime/preprocessing.py), numpy's BLAS in the exact retrieval search
and faiss's OpenMP in the graph search (runtime/nearest.py). Each takes every core by default, which on a
robot are the cores other nodes need (docs/node.md, parameter ``num_threads``). These three settings hold for
the whole process, as the libraries keep them.
"""
from __future__ import annotations

import cv2
from threadpoolctl import threadpool_limits

from . import nearest


def limit_cpu_threads(count: int) -> None:
    """At most ``count`` (> 0) threads for OpenCV, numpy's BLAS and faiss, from now on in this process."""
    count = int(count)
    if count <= 0:
        raise ValueError(f"a thread limit must be positive, not {count}")
    cv2.setNumThreads(count)
    threadpool_limits(limits=count, user_api="blas")
    nearest.limit_threads(count)
