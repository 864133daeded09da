"""A run's ROS 2 bag (results/<run-id>/ros2/) read by two implementations xneck did not write:
rosbags (with no type store of its own: every type from the bag's ros2msg schemas) and
mcap-ros2-support. Every value equals the record's CSV files; both decode the same messages.

usage: check_bag.py RUN_DIR [RUN_DIR ...]
       check_bag.py --same RUN_DIR_A RUN_DIR_B   (the two bags hold the same messages)
"""
import csv
import math
import sys
from collections import Counter, defaultdict
from pathlib import Path

from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader

TOPICS = {
    "/xneck/joint_states": "sensor_msgs/msg/JointState",
    "/xneck/tensions": "sensor_msgs/msg/JointState",
    "/xneck/reference": "sensor_msgs/msg/JointState",
    "/xneck/tool_pose": "geometry_msgs/msg/PoseStamped",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def rows(run_dir, stream):
    path = run_dir / f"{stream}.csv"
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def ns(t):
    """The recorder's stamp of a run time: rounded to the nanosecond."""
    return max(0, round(float(t) * 1e9))


def stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def check(condition, what):
    if not condition:
        raise AssertionError(what)


def check_stamp(header, t, what):
    # Python rounds half to even, Rust half away from zero: equal but for an exact tie.
    check(abs(stamp_ns(header) - ns(t)) <= 1, f"{what}: stamp {stamp_ns(header)} ns, CSV time {t} s")


def quaternion(v):
    angle = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if angle == 0.0:
        return (0.0, 0.0, 0.0, 1.0)
    s = math.sin(angle / 2.0) / angle
    return (v[0] * s, v[1] * s, v[2] * s, math.cos(angle / 2.0))


def read_rosbags(bag):
    messages = defaultdict(list)
    with AnyReader([bag]) as reader:
        for connection in reader.connections:
            check(connection.topic in TOPICS, f"unexpected topic {connection.topic}")
            check(connection.msgtype == TOPICS[connection.topic], f"{connection.topic}: {connection.msgtype}")
            check(connection.msgdef.data, f"{connection.topic}: no message definition in the bag")
            qos = connection.ext.offered_qos_profiles
            check(len(qos) == 1 and qos[0].reliability.name == "RELIABLE", f"{connection.topic}: QoS {qos}")
        for connection, timestamp, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            check(timestamp == stamp_ns(message.header), f"{connection.topic}: log time {timestamp} != stamp")
            messages[connection.topic].append(message)
        counts = {c.topic: c.msgcount for c in reader.connections}
    for topic, n in counts.items():
        check(len(messages[topic]) == n, f"{topic}: {len(messages[topic])} messages, metadata says {n}")
    return dict(messages)


def check_joint_states(states, joint_states, tensions):
    check(len(joint_states) == len(states) and len(tensions) == len(states),
          f"{len(states)} CSV states, {len(joint_states)} joint states, {len(tensions)} tensions")
    joints = sum(1 for c in (states[0] if states else {}) if c.startswith("alpha_rad_"))
    names = [f"alpha_{i}" for i in range(1, joints + 1)]
    for row, js, tn in zip(states, joint_states, tensions):
        what = f"joint state seq {row['seq']}"
        check_stamp(js.header, row["sim_time_s"], what)
        check(list(js.name) == names, f"{what}: names {list(js.name)}")
        check(list(js.position) == [float(row[f"alpha_rad_{i}"]) for i in range(1, joints + 1)], f"{what}: position")
        check(list(js.velocity) == [float(row[f"alpha_dot_rad_s_{i}"]) for i in range(1, joints + 1)],
              f"{what}: velocity")
        check(len(js.effort) == 0, f"{what}: effort")
        check_stamp(tn.header, row["sim_time_s"], f"tensions of {what}")
        check(list(tn.name) == ["tendon_left", "tendon_right"], f"{what}: tendon names {list(tn.name)}")
        check(list(tn.effort) == [float(row["tension_n_l"]), float(row["tension_n_r"])], f"{what}: tensions")
        check(len(tn.position) == 0 and len(tn.velocity) == 0, f"{what}: tension positions")


def check_references(references, messages):
    check(len(messages) == len(references), f"{len(references)} CSV references, {len(messages)} messages")
    # Sorted by stamp in the bag; the CSV is in arrival order (the same, the times increase).
    for row, m in zip(references, messages):
        what = f"reference seq {row['seq']}"
        check_stamp(m.header, row["time_s"], what)
        check(list(m.name) == ["q", "y"], f"{what}: names {list(m.name)}")
        check(list(m.position) == [float(row["q_d"]), float(row["y_d"])], f"{what}: position")


def check_poses(poses, messages):
    check(len(messages) == len(poses), f"{len(poses)} CSV poses, {len(messages)} messages")
    for row, m in zip(poses, messages):
        what = f"tool pose seq {row['seq']}"
        check_stamp(m.header, row["time_s"], what)
        check(m.header.frame_id == "world", f"{what}: frame {m.header.frame_id}")
        p = m.pose.position
        check((p.x, p.y, p.z) == tuple(float(row[f"position_m_{a}"]) for a in "xyz"), f"{what}: position")
        expected = quaternion([float(row[f"orientation_rad_{a}"]) for a in "xyz"])
        o = m.pose.orientation
        check(all(abs(a - b) <= 1e-15 for a, b in zip((o.x, o.y, o.z, o.w), expected)), f"{what}: orientation")


def check_diagnostics(states, messages):
    seconds = defaultdict(Counter)
    last_time = {}
    for row in states:
        k = int(max(0.0, float(row["sim_time_s"])))
        flags = int(row["flags"])
        seconds[k]["states"] += 1
        seconds[k]["deadline_misses"] += flags & 1
        seconds[k]["safe_mode_states"] += (flags >> 1) & 1
        last_time[k] = row["sim_time_s"]
    check(len(messages) == len(seconds), f"{len(seconds)} simulated seconds, {len(messages)} diagnostics")
    totals = Counter()
    for k, m in zip(sorted(seconds), messages):
        check(len(m.status) == 1, f"second {k}: {len(m.status)} statuses")
        status = m.status[0]
        values = {kv.key: kv.value for kv in status.values}
        totals.update(seconds[k])
        expected = {
            "second": k,
            "states": seconds[k]["states"],
            "deadline_misses": seconds[k]["deadline_misses"],
            "safe_mode_states": seconds[k]["safe_mode_states"],
            "deadline_misses_total": totals["deadline_misses"],
            "safe_mode_states_total": totals["safe_mode_states"],
        }
        for key, value in expected.items():
            check(values.get(key) == str(value), f"second {k}: {key} = {values.get(key)}, the CSV gives {value}")
        level = 2 if seconds[k]["safe_mode_states"] else 1 if seconds[k]["deadline_misses"] else 0
        check(status.level == level, f"second {k}: level {status.level}, expected {level}")
        check_stamp(m.header, last_time[k], f"diagnostics of second {k}")


def plain(value):
    """A decoded message as nested tuples and lists, whichever library decoded it."""
    if isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        items = value.tolist() if hasattr(value, "tolist") else value
        return [plain(v) for v in items]
    fields = getattr(value, "__slots__", None) or getattr(value, "__dataclass_fields__", None) or vars(value)
    # Constants (OK, WARN, …: upper case) are fields of rosbags' classes, not of the message.
    return {f: plain(getattr(value, f)) for f in fields if not f.startswith("_") and not f.isupper()}


def check_mcap_ros2(bag, messages):
    """mcap-ros2-support decodes the same messages, field for field."""
    decoded = defaultdict(list)
    for file in sorted(bag.glob("*.mcap")):
        for m in read_ros2_messages(str(file)):
            decoded[m.channel.topic].append(m.ros_msg)
    check(set(decoded) == set(messages), f"mcap-ros2-support topics {sorted(decoded)}")
    for topic, ours in messages.items():
        theirs = decoded[topic]
        check(len(theirs) == len(ours), f"{topic}: mcap-ros2-support decoded {len(theirs)} of {len(ours)}")
        # Both in log-time order; stamps are unique per topic.
        by_stamp = {stamp_ns(m.header): m for m in theirs}
        for m in ours:
            a, b = plain(m), plain(by_stamp[stamp_ns(m.header)])
            check(a == b, f"{topic}: rosbags {a} != mcap-ros2-support {b}")


def check_same(a, b):
    """Two bags hold the same messages on the same topics (in stamp order per topic)."""
    def contents(run_dir):
        return {t: [plain(m) for m in ms] for t, ms in read_rosbags(run_dir / "ros2").items()}
    first, second = contents(a), contents(b)
    check(first.keys() == second.keys(), f"topics {sorted(first)} and {sorted(second)}")
    for topic in first:
        check(first[topic] == second[topic], f"{topic}: {a} and {b} differ")
    print(f"{a.name} and {b.name}: the same {sum(map(len, first.values()))} messages")


def main():
    if sys.argv[1] == "--same":
        check_same(Path(sys.argv[2]), Path(sys.argv[3]))
        return
    for run_dir in map(Path, sys.argv[1:]):
        bag = run_dir / "ros2"
        messages = read_rosbags(bag)
        states = rows(run_dir, "joint_state")
        of = lambda topic: messages.get(topic, [])
        check_joint_states(states, of("/xneck/joint_states"), of("/xneck/tensions"))
        check_references(rows(run_dir, "reference"), of("/xneck/reference"))
        check_poses(rows(run_dir, "tool_pose"), of("/xneck/tool_pose"))
        check_diagnostics(states, of("/diagnostics"))
        check_mcap_ros2(bag, messages)
        counts = ", ".join(f"{t} {len(m)}" for t, m in sorted(messages.items()))
        print(f"{run_dir.name}: rosbags and mcap-ros2-support agree with the CSV files: {counts}")


if __name__ == "__main__":
    main()
