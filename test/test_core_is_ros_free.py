"""eposenet_core must never import rclpy: it trains and tests on machines without ROS."""
import ast
import subprocess
import sys
from pathlib import Path

CORE = Path(__file__).resolve().parent.parent / "eposenet_core"
ROS_MODULES = {"rclpy", "rosidl_runtime_py", "sensor_msgs", "geometry_msgs", "std_msgs", "diagnostic_msgs"}


def ros_imports(source: str) -> set:
    """Top-level module names of ROS packages imported anywhere in ``source``."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return found & ROS_MODULES


def test_no_core_module_imports_ros():
    offenders = {p.name: ros_imports(p.read_text()) for p in CORE.rglob("*.py")}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_checker_catches_an_rclpy_import():
    assert ros_imports("import os\nfrom rclpy.node import Node\n") == {"rclpy"}
    assert ros_imports("def f():\n    import sensor_msgs.msg\n") == {"sensor_msgs"}


def test_importing_core_with_rclpy_blocked():
    """Import every core module in an interpreter where rclpy cannot be imported."""
    modules = sorted(".".join(p.relative_to(CORE.parent).with_suffix("").parts).removesuffix(".__init__")
                     for p in CORE.rglob("*.py"))
    assert "eposenet_core.runtime.onnx_runner" in modules and "eposenet_core.data.datasets.bag" in modules
    code = "import sys; sys.modules['rclpy'] = None\n" + "".join(f"import {m}\n" for m in modules)
    subprocess.run([sys.executable, "-c", code], check=True)
