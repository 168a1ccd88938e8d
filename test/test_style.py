"""PEP 8 (lines up to 120) and pyflakes over the project's Python: unused code fails the suite."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TREES = ["eposenet_core", "eposenet_ros", "bench", "tools", "test", "setup.py"]


def test_pycodestyle_is_clean():
    result = subprocess.run([sys.executable, "-m", "pycodestyle", *TREES], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout


def test_pyflakes_is_clean():
    result = subprocess.run([sys.executable, "-m", "pyflakes", *TREES], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout
