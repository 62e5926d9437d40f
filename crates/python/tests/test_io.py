"""supportive.io.read_bag against bags written by rosbags itself: every bag
format, the feature flattening, resampling, labels, task starts, and bad
bags raising ValueError naming what is wrong."""

import pathlib

import numpy as np
import pytest

rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

import supportive as sp  # noqa: E402
from supportive.io import read_bag  # noqa: E402

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
ROS1 = get_typestore(Stores.ROS1_NOETIC)
SEC = 1_000_000_000
TASKS = pathlib.Path(__file__).resolve().parents[3] / "configs" / "tasks"


def array_msg(store, values):
    t = store.types
    layout = t["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    return t["std_msgs/msg/Float32MultiArray"](layout=layout, data=np.asarray(values, dtype=np.float32))


def write(path, messages, fmt="ros2"):
    """Writes `messages`: (topic, time in ns, message) in time order."""
    store = ROS1 if fmt == "ros1" else ROS2
    if fmt == "ros1":
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    with writer as w:
        conns = {}
        for topic, stamp, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=store)
            raw = store.serialize_ros1(msg, msg.__msgtype__) if fmt == "ros1" else store.serialize_cdr(msg, msg.__msgtype__)
            w.write(conns[topic], stamp, raw)
    return path


def frames_bag(path, frames, fmt="ros2", start=0):
    """One Float32MultiArray message per frame, 10 Hz."""
    store = ROS1 if fmt == "ros1" else ROS2
    return write(path, [("/features", start + i * SEC // 10, array_msg(store, f)) for i, f in enumerate(frames)], fmt)


@pytest.mark.parametrize("fmt", ["ros1", "ros2", "mcap"])
def test_every_bag_format_gives_the_frames_written(tmp_path, fmt):
    frames = np.array([[0, 1, 0.5], [1, 1, 2.5], [0, 0, -1.0]])
    name = "rec.bag" if fmt == "ros1" else "rec"
    bag = frames_bag(tmp_path / name, frames, fmt)
    X, lengths = read_bag(bag, "/features")
    np.testing.assert_array_equal(X, frames)
    np.testing.assert_array_equal(lengths, [3])
    if fmt != "ros1":
        # The storage file inside a ROS 2 bag reads the same (a bare MCAP or .db3 file).
        inner = next(p for p in pathlib.Path(bag).iterdir() if p.suffix in (".mcap", ".db3"))
        X2, _ = read_bag(inner, ["/features"])
        np.testing.assert_array_equal(X2, frames)


def test_one_sequence_per_bag_and_simulated_data_round_trip(tmp_path):
    task = sp.Task.load(TASKS / "chair.toml")
    X, lengths, Y = sp.simulate(task, 4, seed=3)
    bags, at = [], 0
    for i, n in enumerate(lengths):
        bags.append(frames_bag(tmp_path / f"run{i}", X[at : at + n]))
        at += n
    Xb, Lb = read_bag(bags, "/features")
    np.testing.assert_array_equal(Xb, X)
    np.testing.assert_array_equal(Lb, lengths)
    # The frames feed the models as they are.
    hmm = sp.BernoulliHMM(4, random_state=0, n_iter=5).fit(Xb, Lb)
    assert np.isfinite(hmm.score(Xb, Lb))


def test_messages_are_flattened_in_definition_order(tmp_path):
    t = ROS2.types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="arm")
    joints = [
        t["sensor_msgs/msg/JointState"](
            header=header,
            name=["a", "b"],
            position=np.array([0.1 * i, 0.2], dtype=np.float64),
            velocity=np.array([1.0, 2.0]),
            effort=np.array([], dtype=np.float64),
        )
        for i in range(3)
    ]
    flags = [t["std_msgs/msg/Bool"](data=v) for v in (True, False, True)]
    msgs = []
    for i in range(3):
        msgs.append(("/joints", i * SEC, joints[i]))
        msgs.append(("/gripper", i * SEC + 1, flags[i]))
    bag = write(tmp_path / "mixed", msgs)
    # One frame per /joints message; /gripper's latest message at or before it (the first
    # /joints message precedes every /gripper one, so the frames start at the second).
    X, lengths = read_bag(bag, ["/gripper", "/joints"])
    np.testing.assert_allclose(X, [[1, 0, 0.2, 1, 2], [0, 0.1, 0.2, 1, 2], [1, 0.2, 0.2, 1, 2]])
    X, _ = read_bag(bag, ["/joints", "/gripper"])
    np.testing.assert_allclose(X, [[0.1, 0.2, 1, 2, 1], [0.2, 0.2, 1, 2, 0]])
    # Chosen fields, per topic or for all.
    X, _ = read_bag(bag, ["/joints", "/gripper"], fields={"/joints": ["position[0]", "velocity"]})
    np.testing.assert_allclose(X, [[0.1, 1, 2, 1], [0.2, 1, 2, 0]])
    X, _ = read_bag(bag, "/joints", fields=["position[1]"])
    np.testing.assert_allclose(X, [[0.2], [0.2], [0.2]])


def test_a_rate_resamples_with_the_latest_message(tmp_path):
    # Messages at 0, 0.1, 0.35 s; at 20 Hz the frames are at 0, 0.05, ..., 0.35 s.
    msgs = [("/f", int(s * SEC), array_msg(ROS2, [v])) for s, v in [(0.0, 1), (0.1, 2), (0.35, 3)]]
    bag = write(tmp_path / "r", msgs)
    X, lengths = read_bag(bag, "/f", rate=20)
    np.testing.assert_array_equal(X[:, 0], [1, 1, 2, 2, 2, 2, 2, 3])
    np.testing.assert_array_equal(lengths, [8])
    X, _ = read_bag(bag, "/f", rate=4)  # 0, 0.25 s
    np.testing.assert_array_equal(X[:, 0], [1, 2])


def test_labels_and_task_starts(tmp_path):
    t = ROS2.types
    s = lambda text: t["std_msgs/msg/String"](data=text)  # noqa: E731
    empty = t["std_msgs/msg/Empty"]()
    msgs = [
        ("/start", 0, empty),
        ("/labels", 0, s("hold")),
        ("/f", 1, array_msg(ROS2, [0])),
        ("/labels", 2, s("hold, bring_seat")),
        ("/f", 3, array_msg(ROS2, [1])),
        ("/start", 4, empty),
        ("/labels", 4, s("")),
        ("/f", 5, array_msg(ROS2, [2])),
        ("/f", 6, array_msg(ROS2, [3])),
    ]
    bag = write(tmp_path / "demo", msgs)
    X, lengths, Y = read_bag(bag, "/f", labels="/labels", starts="/start")
    np.testing.assert_array_equal(X[:, 0], [0, 1, 2, 3])
    np.testing.assert_array_equal(lengths, [2, 2])
    # Columns in sorted order by default: bring_seat, hold.
    np.testing.assert_array_equal(Y, [[0, 1], [1, 1], [0, 0], [0, 0]])
    _, _, Y = read_bag(bag, "/f", labels="/labels", behaviours=["hold", "bring_seat", "clean_up"])
    np.testing.assert_array_equal(Y, [[1, 0, 0], [1, 1, 0], [0, 0, 0], [0, 0, 0]])
    with pytest.raises(ValueError, match="bring_seat"):
        read_bag(bag, "/f", labels="/labels", behaviours=["hold"])


def test_bad_bags_raise_value_error_naming_the_problem(tmp_path):
    bag = frames_bag(tmp_path / "ok", [[0, 1], [1, 0]])
    with pytest.raises(ValueError, match=r"no topic /camera.*/features"):
        read_bag(bag, ["/features", "/camera"])
    with pytest.raises(ValueError, match="labels"):
        read_bag(bag, "/features", labels="/labels")
    with pytest.raises(ValueError, match="no field `pose`"):
        read_bag(bag, "/features", fields=["pose"])
    with pytest.raises(ValueError, match="index 5"):
        read_bag(bag, "/features", fields=["data[5]"])
    with pytest.raises(ValueError, match="rate"):
        read_bag(bag, "/features", rate=0)
    with pytest.raises(ValueError, match="not among the topics"):
        read_bag(bag, "/features", fields={"/other": ["data"]})
    with pytest.raises(ValueError, match="no bag"):
        read_bag([], "/features")
    with pytest.raises(FileNotFoundError):
        read_bag(tmp_path / "missing.bag", "/features")
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    with pytest.raises(ValueError, match="junk.bag: cannot read the bag"):
        read_bag(junk, "/features")
    ragged = write(tmp_path / "ragged", [("/f", 0, array_msg(ROS2, [1, 2])), ("/f", 1, array_msg(ROS2, [1]))])
    with pytest.raises(ValueError, match=r"topic /f, message 1: 1 features, where the topic's first message had 2"):
        read_bag(ragged, "/f")
    s = ROS2.types["std_msgs/msg/String"](data="x")
    text = write(tmp_path / "text", [("/f", 0, array_msg(ROS2, [1])), ("/s", 0, s)])
    with pytest.raises(ValueError, match="no numeric field"):
        read_bag(text, ["/f", "/s"])
    marks = write(tmp_path / "late", [("/f", 0, array_msg(ROS2, [1])), ("/start", 5, ROS2.types["std_msgs/msg/Empty"]())])
    with pytest.raises(ValueError, match="has no frame"):
        read_bag(marks, "/f", starts="/start")


def test_the_ros_bag_example_runs(tmp_path):
    import subprocess
    import sys

    example = pathlib.Path(__file__).resolve().parents[1] / "examples" / "ros_bag.py"
    out = subprocess.run([sys.executable, str(example), "--out", str(tmp_path)], capture_output=True, text=True, check=True)
    errors = float(out.stdout.split("top-then-legs: ")[1].split()[0])
    assert errors < 3.0, out.stdout
