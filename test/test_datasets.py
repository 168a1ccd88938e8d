"""Every loader on fixtures written in its format, with the pose conventions checked."""
import logging

import cv2
import numpy as np
import pytest

from eposenet_core import geometry
from eposenet_core.data.bags import BagError, BagWriter, header, pose_stamped, read_messages
from eposenet_core.data.datasets import DatasetOptions, detect_format, open_dataset
from eposenet_core.data.datasets.synthetic import SyntheticDataset
from eposenet_core.data.image_codec import encode_compressed, encode_image

MS = 1_000_000


def assert_same_poses(a, b):
    assert np.allclose(a.positions, b.positions, atol=1e-6)
    assert np.allclose(geometry.orientation_error_deg(a.quaternions, b.quaternions), 0, atol=1e-4)


def test_synthetic_train_and_test_come_from_different_trajectories(tiny_spec):
    train, test = SyntheticDataset(tiny_spec, "train"), SyntheticDataset(tiny_spec, "test")
    distances = np.linalg.norm(test.positions[:, None] - train.positions[None], axis=2)
    assert distances.min() > 0.01  # no test frame is a copy of a training frame
    frame = train[0]
    assert frame.image.shape == (24, 32, 3) and frame.image.dtype == np.uint8
    assert frame.image.std() > 10  # textured, not blank
    again = SyntheticDataset(tiny_spec, "train")[0]
    assert np.array_equal(frame.image, again.image)  # seed-determined


def test_seven_scenes_folder_round_trips_the_synthetic_scene(synth_7scenes, tiny_spec):
    assert detect_format(synth_7scenes) == "7scenes"
    for split in ("train", "test"):
        loaded = open_dataset(synth_7scenes, split)
        reference = SyntheticDataset(tiny_spec, split)
        assert len(loaded) == len(reference)
        assert_same_poses(loaded, reference)
        assert np.array_equal(loaded[2].image, reference[2].image)


def write_cambridge(folder, rows):
    folder.mkdir()
    lines = ["Visual Landmark Dataset V1", "ImageFile, Camera Position [X Y Z W P Q R]", ""]
    image = np.full((8, 8, 3), 90, np.uint8)
    for name, values in rows:
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(folder / name), image)
        lines.append(name + " " + " ".join(f"{v:.10g}" for v in values))
    (folder / "dataset_train.txt").write_text("\n".join(lines) + "\n")
    (folder / "dataset_test.txt").write_text("\n".join(lines) + "\n")


def test_cambridge_rotation_comes_out_camera_to_world(tmp_path, caplog):
    # world-to-camera rotation: 30 degrees about z, then 20 about x
    r_wc = geometry.quaternion_to_matrix(geometry.quaternion_from_axis_angle([1, 0, 0], np.radians(20))) @ \
        geometry.quaternion_to_matrix(geometry.quaternion_from_axis_angle([0, 0, 1], np.radians(30)))
    q_wc = geometry.matrix_to_quaternion(r_wc)
    rows = [("seq1/frame00001.png", [1.0, 2.0, 3.0, *q_wc]),
            ("seq1/frame00002.png", [2e4, 0.0, 0.0, 1, 0, 0, 0]),
            ("seq1/frame00003.png", [float("nan"), 0.0, 0.0, 1, 0, 0, 0])]
    write_cambridge(tmp_path / "Scene", rows)
    assert detect_format(tmp_path / "Scene") == "cambridge"
    with caplog.at_level(logging.WARNING):
        data = open_dataset(tmp_path / "Scene", "train")
    assert len(data) == 1 and data.skipped == 2
    assert "skipped 2 rows" in caplog.text
    assert np.allclose(data.positions[0], [1, 2, 3])
    assert np.allclose(geometry.quaternion_to_matrix(data.quaternions[0]), r_wc.T)
    assert data[0].image.shape == (8, 8, 3)


def test_synthetic_bag_loads_with_ground_truth(synth_bags, tiny_spec):
    assert detect_format(synth_bags / "train") == "bag"
    loaded = open_dataset(synth_bags / "train")
    reference = SyntheticDataset(tiny_spec, "train")
    assert loaded.image_topic == "/camera/image_raw" and loaded.pose_topic == "/ground_truth/pose"
    assert_same_poses(loaded, reference)
    assert np.array_equal(loaded[5].image, reference[5].image)
    assert loaded.dropped_no_pose == 0


def test_synthetic_bag_is_readable_by_rosbags(synth_bags):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([synth_bags / "test"], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {"/camera/image_raw": 6, "/camera/camera_info": 6, "/ground_truth/pose": 6}
        connection = [c for c in reader.connections if c.topic == "/camera/camera_info"][0]
        _, _, raw = next(iter(reader.messages(connections=[connection])))
        info = reader.deserialize(raw, connection.msgtype)
        assert info.width == 32 and info.k[8] == 1.0


def raw_image(t_ms, image):
    """sensor_msgs/Image fields of an rgb8 image stamped ``t_ms``."""
    h, w = image.shape[:2]
    return {"header": header(t_ms * MS, "cam"), "height": h, "width": w, "encoding": "rgb8", "is_bigendian": 0,
            "step": 3 * w, "data": encode_image(image)}


def write_pairing_bag(path, compressed=False, pose_type="geometry_msgs/PoseStamped"):
    """Images at 0, 50, 100, 300 ms; poses at 0 and 100 ms moving 1 m along x."""
    image = np.full((4, 6, 3), 128, np.uint8)
    with BagWriter(path) as writer:
        for t in (0, 50, 100, 300):
            if compressed:
                msg = {"header": header(t * MS, "cam"), "format": "png", "data": encode_compressed(image, "png")}
                writer.write("/cam/compressed", "sensor_msgs/CompressedImage", msg, t * MS)
            else:
                writer.write("/cam", "sensor_msgs/Image", raw_image(t, image), t * MS)
        for t, x in ((0, 0.0), (100, 1.0)):
            pose = pose_stamped(t * MS, "map", [x, 0, 0], [1, 0, 0, 0])
            if pose_type != "geometry_msgs/PoseStamped":
                pose["pose"] = {"pose": pose["pose"], "covariance": [0.0] * 36}
            if pose_type == "nav_msgs/Odometry":
                pose["child_frame_id"] = "base"
                pose["twist"] = {"twist": {"linear": {"x": 0.0, "y": 0.0, "z": 0.0},
                                           "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}, "covariance": [0.0] * 36}
            writer.write("/gt", pose_type, pose, t * MS + 1)


@pytest.mark.parametrize("compressed,pose_type", [
    (False, "geometry_msgs/PoseStamped"),
    (True, "geometry_msgs/PoseWithCovarianceStamped"),
    (False, "nav_msgs/Odometry"),
])
def test_bag_pairing_interpolates_and_drops(tmp_path, compressed, pose_type):
    write_pairing_bag(tmp_path / "bag", compressed, pose_type)
    data = open_dataset(tmp_path / "bag", options=DatasetOptions(max_gap_s=0.1))
    assert len(data) == 3 and data.dropped_no_pose == 1
    assert np.allclose(data.positions[:, 0], [0.0, 0.5, 1.0])
    assert data.stamps_ns.tolist() == [0, 50 * MS, 100 * MS]


def test_bag_topic_errors_name_the_choices(tmp_path):
    write_pairing_bag(tmp_path / "bag")
    with pytest.raises(BagError, match="not in the bag"):
        open_dataset(tmp_path / "bag", options=DatasetOptions(image_topic="/nope"))
    with pytest.raises(BagError, match="expected one of"):
        open_dataset(tmp_path / "bag", options=DatasetOptions(image_topic="/gt"))


def test_bare_mcap_file_is_a_bag(tmp_path, synth_bags):
    mcap = next((synth_bags / "test").glob("*.mcap"))
    assert detect_format(mcap) == "bag"
    assert len(open_dataset(mcap)) == 6


def test_truncated_bag_reports_file_and_progress(tmp_path, synth_bags):
    source = next((synth_bags / "train").glob("*.mcap")).read_bytes()
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(source[: len(source) // 2])
    read = []
    with pytest.raises(BagError) as info:
        for message in read_messages(broken):
            read.append(message)
    assert "broken.mcap" in str(info.value)
    assert info.value.messages_read == len(read)


def test_unknown_folder_is_rejected(tmp_path):
    with pytest.raises(ValueError, match="not a 7-Scenes scene"):
        detect_format(tmp_path)


@pytest.mark.parametrize("roll_deg", [0.0, 10.0, -45.0, 170.0])
def test_camera_roll_is_recovered_from_the_rotation(roll_deg):
    from eposenet_core.data.synthetic_scene import camera_roll, camera_rotation

    rotation = camera_rotation(0.7, np.radians(12), np.radians(roll_deg))
    assert np.degrees(camera_roll(rotation)) == pytest.approx(roll_deg, abs=1e-9)
    assert np.allclose(rotation.T @ rotation, np.eye(3))


def test_split_bag_is_read_whole(tmp_path):
    """A bag recorded with --max-bag-size: metadata.yaml lists two files and every frame of both is used."""
    import yaml

    image = np.full((4, 6, 3), 128, np.uint8)

    def frame(writer, t):
        writer.write("/cam", "sensor_msgs/Image", raw_image(t, image), t * MS)

    with BagWriter(tmp_path / "split") as writer:
        for t in (0, 50):
            frame(writer, t)
        writer.write("/gt", "geometry_msgs/PoseStamped", pose_stamped(0, "map", [0, 0, 0], [1, 0, 0, 0]), 1)
    with BagWriter(tmp_path / "second") as writer:
        for t in (100, 150):
            frame(writer, t)
        writer.write("/gt", "geometry_msgs/PoseStamped", pose_stamped(150 * MS, "map", [3, 0, 0], [1, 0, 0, 0]),
                     150 * MS + 1)
    (tmp_path / "second" / "second_0.mcap").rename(tmp_path / "split" / "split_1.mcap")
    metadata_file = tmp_path / "split" / "metadata.yaml"
    metadata = yaml.safe_load(metadata_file.read_text())
    metadata["rosbag2_bagfile_information"]["relative_file_paths"] = ["split_0.mcap", "split_1.mcap"]
    metadata_file.write_text(yaml.safe_dump(metadata))
    data = open_dataset(tmp_path / "split", options=DatasetOptions(max_gap_s=0.2))
    assert data.stamps_ns.tolist() == [0, 50 * MS, 100 * MS, 150 * MS]
    assert np.allclose(data.positions[:, 0], [0.0, 1.0, 2.0, 3.0])
    assert len(list(data.iter_images())) == 4
    (tmp_path / "split" / "split_1.mcap").unlink()
    with pytest.raises(BagError, match="split_1.mcap"):
        open_dataset(tmp_path / "split")


def test_bad_pose_rows_are_skipped_and_counted(tmp_path, caplog):
    image = np.full((4, 6, 3), 128, np.uint8)
    with BagWriter(tmp_path / "bag") as writer:
        for t in (0, 100, 200):
            writer.write("/cam", "sensor_msgs/Image", raw_image(t, image), t * MS)
        rows = [(0, [0, 0, 0], [1, 0, 0, 0]), (50, [float("nan"), 0, 0], [1, 0, 0, 0]),
                (100, [1, 0, 0], [0, 0, 0, 0]), (150, [1.5, 0, 0], [2, 0, 0, 0]), (200, [2, 0, 0], [1, 0, 0, 0])]
        for t, position, quaternion in rows:
            writer.write("/gt", "geometry_msgs/PoseStamped", pose_stamped(t * MS, "map", position, quaternion),
                         t * MS + 1)
    with caplog.at_level(logging.WARNING):
        data = open_dataset(tmp_path / "bag", options=DatasetOptions(max_gap_s=0.2))
    assert data.skipped_bad_poses == 3 and data.summary()["skipped_bad_poses"] == 3
    assert np.allclose(data.positions[:, 0], [0.0, 1.0, 2.0])  # interpolated over the good rows only
    assert "skipped 3 pose messages" in caplog.text


def test_ground_truth_of_the_base_becomes_the_camera_pose_with_the_mounting():
    """--camera-mounting turns base poses into camera poses; the node's mounting turns them back."""
    from eposenet_core.data.datasets import DatasetOptions, open_dataset
    from eposenet_core.runtime.mounting import Mounting
    from eposenet_core.data.synthetic_scene import SyntheticSpec

    spec = SyntheticSpec(seed=3, width=32, height=24, train_frames=12, test_frames=6)
    mount = [0.2, -0.1, 0.5, -0.579228, -0.40558, -0.40558, 0.579228]  # (x, y, z, w) unlike its (w, x, y, z)
    base = open_dataset(None, "train", DatasetOptions(synthetic=spec))
    camera = open_dataset(None, "train", DatasetOptions(synthetic=spec, camera_mounting=mount))
    mounting = Mounting.from_parameter(mount)
    assert np.abs(camera.positions - base.positions).max() > 0.1  # the lever arm moved every pose
    for k in range(len(base)):
        position, quaternion = mounting.base_pose(camera.positions[k], camera.quaternions[k])
        assert np.allclose(position, base.positions[k], atol=1e-9)
        q = base.quaternions[k]
        assert min(np.abs(quaternion - q).max(), np.abs(quaternion + q).max()) < 1e-9
    with pytest.raises(ValueError, match="camera_mounting"):
        open_dataset(None, "train", DatasetOptions(synthetic=spec, camera_mounting=[0, 0, 0, 0, 0, 0, 3]))
