"""The installed `localizer` command as its own process, and the colcon / `ros2 run` layout."""
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ros_harness import Graph, image_message, next_domain_id, wait_until

ROOT = Path(__file__).resolve().parent.parent
VENV_BIN = Path(sys.executable).parent
PICTURE = np.random.default_rng(3).integers(0, 256, size=(30, 40, 3), dtype=np.uint8)


def node_env(domain_id, extra=None):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    env.update(extra or {})
    return env


def start_localizer(executable, model, graph, *ros_args, env_extra=None):
    cmd = [str(executable), "--ros-args", *ros_args, "-p", f"model_path:={model}", "-p", "frame_id:=proc_map",
           "-r", "image:=/cam/image_raw"]
    return subprocess.Popen(cmd, env=node_env(graph.domain_id, env_extra), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def answers_then_stops(proc, graph, sig):
    try:
        if not wait_until(lambda: graph.image_pub.get_subscription_count() > 0 or proc.poll() is not None, 60) \
                or proc.poll() is not None:
            proc.kill()
            pytest.fail(f"localizer did not come up: {proc.communicate()[1][-2000:]}")
        graph.wait_for_subscriber(timeout=60)
        pose = graph.send_and_wait(image_message(PICTURE, 42_000_000_123), timeout=60)
        assert pose.header.frame_id == "proc_map"
        assert (pose.header.stamp.sec, pose.header.stamp.nanosec) == (42, 123)
    finally:
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "Traceback" not in err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_installed_command_answers_and_exits_cleanly(tiny_model, sig):
    graph = Graph(image_topic="/cam/image_raw", pose_topic="/pose")
    try:
        proc = start_localizer(VENV_BIN / "localizer", tiny_model, graph,
                               "--params-file", str(ROOT / "config" / "localizer.yaml"))
        answers_then_stops(proc, graph, sig)
    finally:
        graph.close()


def test_node_answers_over_dds_with_torch_unimportable(tiny_model, tmp_path):
    """The node's own process, started with torch and escnn blocked, localizes an ONNX model's frames."""
    launcher = tmp_path / "localizer_without_torch.py"
    launcher.write_text("import sys\nsys.modules['torch'] = None\nsys.modules['escnn'] = None\n"
                        "from eposenet_ros.localizer import main\nraise SystemExit(main())\n")
    graph = Graph(image_topic="/cam/image_raw", pose_topic="/pose")
    try:
        cmd = [sys.executable, str(launcher), "--ros-args", "-p", f"model_path:={tiny_model}", "-p",
               "frame_id:=proc_map", "-r", "image:=/cam/image_raw"]
        proc = subprocess.Popen(cmd, env=node_env(graph.domain_id), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        answers_then_stops(proc, graph, signal.SIGINT)
    finally:
        graph.close()


# one case for each kind of start-up error run_node turns into a line (the node's own checks, rclpy's
# parameter checks); test_localizer_node checks more of each kind in-process
@pytest.mark.parametrize("args,expected", [
    (["-p", "model_path:=/nonexistent/model.pt"], "cannot load model_path"),
    (["-p", "max_image_pixels:=0"], "bad parameter"),
])
def test_startup_errors_are_one_line_and_non_zero(tiny_model, args, expected):
    cmd = [str(VENV_BIN / "localizer"), "--ros-args", "-p", f"model_path:={tiny_model}", *args]
    result = subprocess.run(cmd, env=node_env(next_domain_id()), capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert expected in result.stderr
    assert "Traceback" not in result.stderr


def test_truncated_model_file_is_a_startup_error(tiny_model, tmp_path):
    broken = tmp_path / "broken.pt"
    broken.write_bytes(Path(tiny_model).read_bytes()[:2000])
    result = subprocess.run([str(VENV_BIN / "localizer"), "--ros-args", "-p", f"model_path:={broken}"],
                            env=node_env(next_domain_id()), capture_output=True, text=True, timeout=60)
    assert result.returncode == 1 and "broken.pt" in result.stderr and "Traceback" not in result.stderr


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory):
    """`colcon build` of a copy of the repository's tracked and untracked-but-not-ignored files."""
    ws = tmp_path_factory.mktemp("ws")
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()
    src = ws / "src" / "eposenet_ros"
    for name in files:
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    result = subprocess.run([str(VENV_BIN / "colcon"), "build", "--base-paths", "src"], cwd=ws,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    return ws / "install"


def test_colcon_build_installs_the_executable_and_index_marker(colcon_install):
    prefix = colcon_install / "eposenet_ros"
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "eposenet_ros").is_file()
    assert (prefix / "share" / "eposenet_ros" / "package.xml").is_file()
    assert (prefix / "share" / "eposenet_ros" / "config" / "localizer.yaml").is_file()
    assert os.access(prefix / "lib" / "eposenet_ros" / "localizer", os.X_OK)


def test_runs_the_executable_the_way_ros2_run_does(colcon_install, tiny_model, monkeypatch):
    from ament_index_python.packages import get_package_prefix

    prefix = colcon_install / "eposenet_ros"
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{prefix}{os.pathsep}{sys.prefix}")
    executable = Path(get_package_prefix("eposenet_ros")) / "lib" / "eposenet_ros" / "localizer"
    assert executable == prefix / "lib" / "eposenet_ros" / "localizer"
    assert os.access(executable, os.X_OK)
    site = next((prefix / "lib").glob("python3*/site-packages"))
    graph = Graph(image_topic="/cam/image_raw", pose_topic="/pose")
    try:
        proc = start_localizer(executable, tiny_model, graph, env_extra={
            "PYTHONPATH": f"{site}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
            "AMENT_PREFIX_PATH": f"{prefix}{os.pathsep}{sys.prefix}"})
        answers_then_stops(proc, graph, signal.SIGINT)
    finally:
        graph.close()


@pytest.mark.skipif(shutil.which("ros2") is None, reason="no ros2 CLI on PATH (PyPI ROS wheels ship none)")
def test_ros2_run_starts_the_node(colcon_install, tiny_model):
    graph = Graph(image_topic="/cam/image_raw", pose_topic="/pose")
    try:
        cmd = ["ros2", "run", "eposenet_ros", "localizer", "--ros-args", "-p", f"model_path:={tiny_model}",
               "-p", "frame_id:=proc_map", "-r", "image:=/cam/image_raw"]
        env = node_env(graph.domain_id, {"AMENT_PREFIX_PATH": f"{colcon_install / 'eposenet_ros'}{os.pathsep}"
                                         f"{os.environ.get('AMENT_PREFIX_PATH', '')}"})
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        answers_then_stops(proc, graph, signal.SIGINT)
    finally:
        graph.close()
