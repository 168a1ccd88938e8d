"""Make a virtual environment an ament prefix for eposenet_ros.

pip's editable install puts console scripts in VENV/bin and skips setup.py's
data_files, so this adds what `ros2 run eposenet_ros EXE` resolves through the
ament index: the package marker, package.xml and VENV/lib/eposenet_ros/EXE.
"""
import shutil
import sys
from importlib.metadata import distribution
from pathlib import Path

PACKAGE = "eposenet_ros"


def main(venv: str) -> None:
    prefix = Path(venv).resolve()
    root = Path(__file__).resolve().parent.parent
    marker_dir = prefix / "share" / "ament_index" / "resource_index" / "packages"
    marker_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(root / "resource" / PACKAGE, marker_dir / PACKAGE)
    share = prefix / "share" / PACKAGE
    share.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(root / "package.xml", share / "package.xml")
    shutil.copytree(root / "config", share / "config", dirs_exist_ok=True)

    lib = prefix / "lib" / PACKAGE
    lib.mkdir(parents=True, exist_ok=True)
    for entry in distribution(PACKAGE).entry_points.select(group="console_scripts"):
        script = prefix / "bin" / entry.name
        if not script.is_file():
            sys.exit(f"ament_layout: {script} is missing; was the project installed into {prefix}?")
        link = lib / entry.name
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(Path("..", "..", "bin", entry.name))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else ".venv")
