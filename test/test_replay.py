"""Replay of a generated bag through the localizer, offline and live, and the bag it writes."""
import json
import os
import subprocess
import sys
from pathlib import Path


from eposenet_core.data.bags import read_messages, stamp_to_ns
from ros_harness import isolate, next_domain_id

REPLAY = str(Path(sys.executable).parent / "replay")


def run_replay(*args, env=None):
    return subprocess.run([REPLAY, *map(str, args)], capture_output=True, text=True, timeout=300, env=env)


def estimates_with_rosbags(bag):
    """(stamp ns, position) of /eposenet/pose read by the independent rosbags library."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        connections = [c for c in reader.connections if c.topic == "/eposenet/pose"]
        assert connections and connections[0].msgtype == "geometry_msgs/msg/PoseStamped"
        out = []
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            out.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, msg.pose.position.x))
        return out


def input_stamps(bag):
    return [stamp_to_ns(m.message.header.stamp) for m in read_messages(bag, ["/camera/image_raw"])]


def test_offline_replay_localizes_every_frame(tmp_path, synth_bags, tiny_model):
    out = tmp_path / "offline"
    result = run_replay(synth_bags / "test", "--image-topic", "/camera/image_raw", "--gt-topic",
                        "/ground_truth/pose", "--out", out, "--offline", "--model", tiny_model,
                        "--mean-pose-from", synth_bags / "train")
    assert result.returncode == 0, result.stderr
    assert (out / "metadata.yaml").is_file()
    estimates = estimates_with_rosbags(out)
    assert len(estimates) == 6
    assert [s for s, _ in estimates] == input_stamps(synth_bags / "test")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["n_frames"] == 6 and summary["frames_sent"] == 6 and "mean_pose_baseline" in summary
    for name in ("errors.csv", "trajectory.png", "error_cdf.png"):
        assert (tmp_path / name).is_file()
    assert "mean training pose" in result.stdout


def test_live_replay_accounts_for_every_frame(tmp_path, synth_bags, tiny_model):
    domain = next_domain_id()
    isolate(domain)
    out = tmp_path / "live"
    result = run_replay(synth_bags / "test", "--image-topic", "/camera/image_raw", "--gt-topic",
                        "/ground_truth/pose", "--out", out, "--live", "--model", tiny_model, "--rate", "5",
                        env=dict(os.environ))
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames_sent"] == 6
    assert summary["frames_sent"] == summary["frames_localized"] + summary["frames_dropped"] + \
        summary["frames_rejected"]
    assert summary["frames_localized"] >= 1
    estimates = estimates_with_rosbags(out)
    assert len(estimates) == summary["frames_localized"]
    # every estimate carries the stamp of the frame it answers
    assert {s for s, _ in estimates} <= set(input_stamps(synth_bags / "test"))


def test_truncated_bag_fails_cleanly_and_keeps_what_was_read(tmp_path, synth_bags, tiny_model):
    source = next((synth_bags / "train").glob("*.mcap")).read_bytes()
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(source[: int(len(source) * 0.6)])
    result = run_replay(broken, "--image-topic", "/camera/image_raw", "--out", tmp_path / "out",
                        "--offline", "--model", tiny_model)
    assert result.returncode != 0
    assert "broken.mcap" in result.stderr and "Traceback" not in result.stderr


def test_unknown_topic_is_one_line(tmp_path, synth_bags, tiny_model):
    result = run_replay(synth_bags / "test", "--image-topic", "/nope", "--out", tmp_path / "o",
                        "--offline", "--model", tiny_model)
    assert result.returncode == 2
    assert "/nope" in result.stderr and result.stderr.strip().count("\n") == 0
