"""A model loaded with num_threads bounds every process-wide CPU pool a frame passes through."""
import os
import subprocess
import sys

import pytest


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="OpenBLAS takes no more threads than cores: one core "
                    "cannot show a limit of one")
def test_a_model_loaded_with_num_threads_bounds_opencv_blas_and_faiss(tiny_model):
    code = ("import cv2\n"
            "from threadpoolctl import threadpool_info, threadpool_limits\n"
            "from eposenet_core.runtime import nearest\n"
            "from eposenet_core.runtime.loader import load_pose_model\n"
            "cv2.setNumThreads(2)\n"
            "threadpool_limits(2, user_api='blas')\n"
            "blas = lambda: sorted(pool['num_threads'] for pool in threadpool_info() if pool['user_api'] == 'blas')\n"
            "print(max(blas()), cv2.getNumThreads(), nearest._threads)\n"
            f"load_pose_model({str(tiny_model)!r}, num_threads=1)\n"
            "print(max(blas()), cv2.getNumThreads(), nearest._threads)\n")
    # numpy's BLAS (and OpenCV's own copy), OpenCV and faiss at two threads before the load, one after
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.splitlines() == ["2 2 0", "1 1 1"]
