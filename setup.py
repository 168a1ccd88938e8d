"""Packaging for eposenet: one ament_python package holding the ROS-free core and the ROS layer."""
from setuptools import find_packages, setup

PACKAGE = "eposenet_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    description="E-PoseNet camera relocalization: equivariant pose regression, trainer and ROS 2 node",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", ["config/localizer.yaml"]),
    ],
    install_requires=[
        # 2.6 is the first release whose torch.load(weights_only=True) cannot be bypassed (CVE-2025-32434)
        "torch>=2.6",
        "numpy>=1.23,<2",
        "escnn>=1.0.10",
        "opencv-python-headless>=4.5",
        "mcap>=1.1",
        "mcap-ros2-support>=0.5",
        "matplotlib>=3.5",
        "tqdm>=4.60",
        "safetensors>=0.4",
        "PyYAML>=5.4",
        # the node's runtime for exported models (no torch needed there) and the export itself
        "onnxruntime>=1.17",
        "onnx>=1.16",
        # the nearest-neighbour search of retrieval databases past numpy's budget (runtime/nearest.py)
        "faiss-cpu>=1.8",
        # bounds numpy's BLAS threads to the node's num_threads (runtime/threads.py)
        "threadpoolctl>=3.1",
        "ml_dtypes<0.6",  # the last releases that build against numpy < 2, which escnn's lie_learn needs
    ],
    extras_require={
        # A system ROS 2 Jazzy install provides these through apt; the PyPI wheels
        # give the same rclpy + Fast DDS inside a plain virtual environment.
        "ros": [
            "ros-jazzy-rclpy>=7.1",
            "ros-jazzy-common-interfaces>=5.3",
            "ros-jazzy-rmw-fastrtps-cpp>=8.4",
        ],
        # the camera-like worlds of eposenet-synth --world: pyrender (the pyrender2 fork, which, unlike
        # pyrender-maintained, admits numpy < 2), its mesh library, and scikit-image's bundled photographs
        "worlds": ["pyrender2>=0.2.2", "trimesh>=4.0", "PyOpenGL>=3.1.9", "scikit-image>=0.22"],
        "test": ["pytest>=7", "pytest-xdist>=3.5", "hypothesis>=6.80", "rosbags>=0.9", "colcon-core>=0.15",
                 "colcon-ros>=0.4", "colcon-python-setup-py>=0.2", "pycodestyle>=2.10", "pyflakes>=3.0",
                 "evo>=1.30"],
    },
    zip_safe=True,
    entry_points={
        "console_scripts": [
            "eposenet-model-info = eposenet_core.commands.model_info:main",
            "eposenet-synth = eposenet_core.commands.synth:cli",
            "eposenet-train = eposenet_core.commands.train:cli",
            "eposenet-eval = eposenet_core.commands.evaluate:cli",
            "eposenet-export = eposenet_core.commands.export:cli",
            "eposenet-features = eposenet_core.commands.features:cli",
            "localizer = eposenet_ros.localizer:main",
            "managed_localizer = eposenet_ros.managed_localizer:main",
            "replay = eposenet_ros.replay:cli",
        ],
    },
)
