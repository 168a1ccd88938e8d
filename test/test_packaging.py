"""The ament_python package shape, and that installed commands resolve the way `ros2 run` does."""
import configparser
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from importlib.metadata import distribution
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "eposenet_ros"


def test_package_xml_is_format_3_ament_python_with_runtime_depends():
    root = ET.parse(ROOT / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == PACKAGE
    assert root.find("export/build_type").text == "ament_python"
    exec_depends = {e.text for e in root.findall("exec_depend")}
    assert {"rclpy", "sensor_msgs", "geometry_msgs", "std_msgs", "diagnostic_msgs"} <= exec_depends
    assert "python3-pytest" in {e.text for e in root.findall("test_depend")}


def test_setup_cfg_puts_scripts_where_ros2_run_looks():
    cfg = configparser.ConfigParser(interpolation=None)
    cfg.read(ROOT / "setup.cfg")
    assert cfg["develop"]["script_dir"] == f"$base/lib/{PACKAGE}"
    assert cfg["install"]["install_scripts"] == f"$base/lib/{PACKAGE}"
    assert (ROOT / "resource" / PACKAGE).is_file()


def console_scripts():
    return [e.name for e in distribution(PACKAGE).entry_points.select(group="console_scripts")]


# Every command resolves and its entry point loads; these two also run from the ament index, in a process of
# their own (one per package side: the ROS replay and a core tool), since running all eight costs a minute of
# torch imports for the same mechanism.
RUN_THROUGH_THE_INDEX = ("replay", "eposenet-eval")


def test_console_scripts_are_on_the_venv_path():
    bin_dir = Path(sys.prefix) / "bin"
    names = console_scripts()
    assert names, "the package declares no console scripts"
    for name in names:
        assert os.access(bin_dir / name, os.X_OK), f"{name} missing from {bin_dir}"


@pytest.mark.parametrize("name", console_scripts())
def test_commands_resolve_through_the_ament_index(name, monkeypatch):
    """get_package_prefix on AMENT_PREFIX_PATH, then lib/eposenet_ros/NAME with the executable bit, calling
    the entry point setup.py declares."""
    from ament_index_python.packages import get_package_prefix

    monkeypatch.setenv("AMENT_PREFIX_PATH", sys.prefix)
    prefix = Path(get_package_prefix(PACKAGE))
    executable = prefix / "lib" / PACKAGE / name
    assert os.access(executable, os.X_OK), f"{executable} is not executable"
    entry = next(e for e in distribution(PACKAGE).entry_points.select(group="console_scripts") if e.name == name)
    script = executable.read_text()
    assert callable(entry.load()) and entry.module in script and entry.attr in script
    if name in RUN_THROUGH_THE_INDEX:
        result = subprocess.run([str(executable), "--help"], capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr
        assert "usage" in result.stdout.lower()


def test_ament_index_lookup_fails_for_a_package_that_is_not_installed(monkeypatch):
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    monkeypatch.setenv("AMENT_PREFIX_PATH", sys.prefix)
    with pytest.raises(PackageNotFoundError):
        get_package_prefix("eposenet_ros_does_not_exist")
