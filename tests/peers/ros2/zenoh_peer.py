"""A ROS 2 peer on Zenoh that xneck did not write (eclipse-zenoh, rosbags) against `xneck-ros2`,
the rmw_zenoh export of a running run:

- xneck's type hash constants (`live/src/ros2/msgs.rs`) equal rosbags' `Typestore.hash_rihs01`,
  an independent computation of REP-2011's RIHS01 hash from the standard definitions;
- it listens where rmw_zenoh's router would (a free loopback port) and finds the export's
  liveliness tokens (`@ros2_lv/...`: the node and each publisher and subscription), each type
  hash in them equal to rosbags' `Typestore.hash_rihs01` of the standard type;
- it subscribes with the keys built from rmw_zenoh's rules (`<domain>/<topic>/<DDS type>/<hash>`)
  and rosbags' type hashes, decodes each attachment with zenoh-ext's deserializer (sequence
  number, source timestamp, GID) and each payload with rosbags' CDR deserializer; every value
  equals the run's CSV files, each topic at most `ros2_rate_hz` per second of run time;
- it publishes `/xneck/target` (`std_msgs/msg/Float64`, degrees) as an rmw_zenoh node would:
  20 deg once the first move has ended moves the arm there; 1000 deg, out of the shaper's
  limits, is refused and counted (the shaper's report), never applied.

usage: zenoh_peer.py XNECK XNECK_ROS2 EXPERIMENT RESULTS_DIR
"""
import json
import math
import os
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh
from rosbags.typesys import Stores, get_typestore
from zenoh import ext

DOMAIN = 0
RATE_HZ = 100.0
PUBLISHED = {
    "/xneck/joint_states": "sensor_msgs/msg/JointState",
    "/xneck/tensions": "sensor_msgs/msg/JointState",
    "/xneck/reference": "sensor_msgs/msg/JointState",
    "/xneck/tool_pose": "geometry_msgs/msg/PoseStamped",
}
TARGET = ("/xneck/target", "std_msgs/msg/Float64")
GOOD_TARGET_DEG = 20.0
BAD_TARGET_DEG = 1000.0
LIMIT_S = 120.0

typestore = get_typestore(Stores.ROS2_JAZZY)


def check(condition, what):
    if not condition:
        raise AssertionError(what)


def dds_name(type_name):
    package, kind, name = type_name.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def key(topic, type_name):
    """rmw_zenoh's data key, from its design document's rule and rosbags' type hash."""
    return f"{DOMAIN}/{topic[1:]}/{dds_name(type_name)}/{typestore.hash_rihs01(type_name)}"


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ns(t):
    return max(0, round(float(t) * 1e9))


def stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def csv_rows(path):
    import csv

    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def by_stamp(rows, column):
    table = {}
    for row in rows:
        table[ns(row[column])] = row
    return table


def lookup(table, stamp, what):
    # Python rounds half to even, Rust half away from zero: equal but for an exact tie.
    for s in (stamp, stamp - 1, stamp + 1):
        if s in table:
            return table[s]
    raise AssertionError(f"{what}: no CSV row at {stamp} ns")


def check_type_hash_constants():
    """xneck's type hash constants (`live/src/ros2/msgs.rs`) equal rosbags' own computation of
    REP-2011's RIHS01 hash from the standard definitions, every one, not only the published."""
    source = (Path(__file__).resolve().parents[3] / "live/src/ros2/msgs.rs").read_text()
    constants = re.findall(r'name: "([a-z_]+/msg/[A-Za-z0-9]+)",\s*type_hash: "(RIHS01_[0-9a-f]{64})"', source)
    names = {name for name, _ in constants}
    check(names >= set(PUBLISHED.values()) | {TARGET[1], "diagnostic_msgs/msg/DiagnosticArray"},
          f"type hash constants of {sorted(names)} only")
    for name, constant in constants:
        computed = typestore.hash_rihs01(name)
        check(constant == computed, f"{name}: xneck's constant {constant}, rosbags computes {computed}")
    return len(constants)


def main():
    hashes_checked = check_type_hash_constants()
    xneck, xneck_ros2, experiment, results = sys.argv[1:5]
    results = Path(results)
    run_id = f"ros2-peer-{os.getpid()}"
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("connect/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)

    lock = threading.Lock()
    tokens = set()
    received = {topic: [] for topic in PUBLISHED}

    def on_token(sample):
        with lock:
            if sample.kind == zenoh.SampleKind.PUT:
                tokens.add(str(sample.key_expr))

    liveliness = session.liveliness().declare_subscriber(f"@ros2_lv/{DOMAIN}/**", on_token, history=True)
    subscribers = []
    for topic, type_name in PUBLISHED.items():
        def on_sample(sample, topic=topic):
            attachment = sample.attachment
            with lock:
                received[topic].append(
                    (bytes(sample.payload.to_bytes()), None if attachment is None else bytes(attachment.to_bytes()),
                     time.time_ns()))
        subscribers.append(session.declare_subscriber(key(topic, type_name), on_sample))

    started_ns = time.time_ns()
    run = subprocess.Popen(
        [xneck, "run", experiment, "--run-id", run_id, "--results", str(results), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    export = subprocess.Popen(
        [xneck_ros2, "--run-id", run_id, "--connect", endpoint, "--ros2-rate-hz", str(RATE_HZ),
         "--ros-domain-id", str(DOMAIN)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + LIMIT_S

        def newest_state_time():
            with lock:
                if not received["/xneck/joint_states"]:
                    return None
                raw = received["/xneck/joint_states"][-1][0]
            m = typestore.deserialize_cdr(raw, "sensor_msgs/msg/JointState")
            return stamp_ns(m.header) * 1e-9

        def wait_for_run_time(t, what):
            while time.monotonic() < deadline:
                now = newest_state_time()
                if now is not None and now >= t:
                    return
                # The messages read the pipes: only once the process has ended (reading them
                # before would wait for that).
                if run.poll() is not None:
                    raise AssertionError(f"the run ended before {what}: {run.stderr.read()}")
                if export.poll() is not None:
                    raise AssertionError(f"xneck-ros2 ended before {what}: {export.stdout.read()} {export.stderr.read()}")
                time.sleep(0.01)
            raise AssertionError(f"no joint state at run time {t} s ({what}) within {LIMIT_S} s")

        # The first move (10 deg, jerk-limited) is at rest by 1.5 s; the second (10 deg more)
        # takes as long, within the 6 s run.
        target_key = key(*TARGET)
        wait_for_run_time(1.5, "the good target")
        for target_deg in (GOOD_TARGET_DEG, BAD_TARGET_DEG):
            message = typestore.types["std_msgs/msg/Float64"](data=target_deg)
            payload = typestore.serialize_cdr(message, "std_msgs/msg/Float64")
            # As rmw_zenoh's publishers do: sequence number, source timestamp, GID.
            attachment = ext.z_serialize((ext.Int64(1), ext.Int64(time.time_ns()), bytes(16)))
            session.put(target_key, bytes(payload), attachment=attachment)
            wait_for_run_time((newest_state_time() or 0.0) + 0.5, "the next target")
        run_out, run_err = run.communicate(timeout=LIMIT_S)
        check(run.returncode == 0, f"xneck run failed ({run.returncode}): {run_err}")
        export_out, export_err = export.communicate(timeout=30)
        check(export.returncode == 0, f"xneck-ros2 failed ({export.returncode}): {export_err}")
    finally:
        for p in (run, export):
            if p.poll() is None:
                p.kill()
                p.wait()
    ended_ns = time.time_ns()
    summary = json.loads(run_out)
    report = json.loads(export_out.strip().splitlines()[-1])
    check(report["run_id"] == run_id and report["ended_by"] in ("the run's stop", "the run's plant exited"),
          f"export report {report}")
    run_dir = results / summary["run_id"]

    # The liveliness tokens: the node, a publisher per topic, the target's subscription.
    with lock:
        found = sorted(tokens)
    session_id = report["session_id"]
    node = f"@ros2_lv/{DOMAIN}/{session_id}/0/0/NN/%/%/xneck"
    check(node in found, f"no node token {node} among {found}")
    entities = {}
    for token in found:
        parts = token.split("/")
        if len(parts) == 13 and parts[2] == session_id:
            _, _, _, nid, eid, kind, enclave, namespace, name, topic, type_name, type_hash, qos = parts
            entities[(kind, topic.replace("%", "/"))] = (type_name, type_hash, qos, eid)
    for kind, (topic, type_name) in [("MP", t) for t in PUBLISHED.items()] + [("MS", TARGET)]:
        check((kind, topic) in entities, f"no {kind} token for {topic} among {found}")
        t, h, qos, _ = entities[(kind, topic)]
        check(t == dds_name(type_name), f"{topic}: token type {t}")
        check(h == typestore.hash_rihs01(type_name), f"{topic}: token hash {h}, rosbags {typestore.hash_rihs01(type_name)}")
        check(qos == "::,10:,:,:,,", f"{topic}: token QoS {qos}")

    states = by_stamp(csv_rows(run_dir / "joint_state.csv"), "sim_time_s")
    references = by_stamp(csv_rows(run_dir / "reference.csv"), "time_s")
    check(states and references, f"no CSV states or references in {run_dir}")
    gids = {}
    counts = {}
    with lock:
        snapshot = {topic: list(samples) for topic, samples in received.items()}
    for topic, samples in snapshot.items():
        type_name = PUBLISHED[topic]
        sequence = []
        last_stamp = None
        for raw, attachment, arrived_ns in samples:
            check(attachment is not None and len(attachment) == 33, f"{topic}: attachment {attachment!r}")
            seq, source_ns, gid = ext.z_deserialize(tuple[ext.Int64, ext.Int64, bytes], zenoh.ZBytes(attachment))
            check(len(gid) == 16, f"{topic}: GID {gid!r}")
            gids.setdefault(topic, gid)
            check(gids[topic] == gid, f"{topic}: the GID changed")
            check(started_ns <= source_ns <= arrived_ns <= ended_ns, f"{topic}: source timestamp {source_ns}")
            sequence.append(seq)
            m = typestore.deserialize_cdr(raw, type_name)
            stamp = stamp_ns(m.header)
            if last_stamp is not None:
                check(stamp - last_stamp >= 1e9 / RATE_HZ * (1 - 1e-6),
                      f"{topic}: {stamp - last_stamp} ns between messages, more than {RATE_HZ} Hz")
            last_stamp = stamp
            if topic == "/xneck/joint_states":
                row = lookup(states, stamp, topic)
                joints = len(m.position)
                check(list(m.name) == [f"alpha_{i}" for i in range(1, joints + 1)], f"{topic}: {m.name}")
                check(list(m.position) == [float(row[f"alpha_rad_{i}"]) for i in range(1, joints + 1)],
                      f"{topic} seq {row['seq']}: position {list(m.position)}")
                check(list(m.velocity) == [float(row[f"alpha_dot_rad_s_{i}"]) for i in range(1, joints + 1)],
                      f"{topic} seq {row['seq']}: velocity")
            elif topic == "/xneck/tensions":
                row = lookup(states, stamp, topic)
                check(list(m.effort) == [float(row["tension_n_l"]), float(row["tension_n_r"])],
                      f"{topic} seq {row['seq']}: effort {list(m.effort)}")
            elif topic == "/xneck/reference":
                row = lookup(references, stamp, topic)
                check(list(m.name) == ["q", "y"], f"{topic}: names {list(m.name)}")
                check(list(m.position) == [float(row["q_d"]), float(row["y_d"])],
                      f"{topic} seq {row['seq']}: position {list(m.position)}")
        check(sequence == list(range(1, len(sequence) + 1)) or topic == "/xneck/tool_pose" and not sequence,
              f"{topic}: sequence numbers {sequence[:5]}... not 1, 2, 3, ...")
        counts[topic] = len(samples)
    check(len(set(gids.values())) == len(gids), f"GIDs not distinct: {gids}")
    duration_s = max(float(r["sim_time_s"]) for r in states.values())
    for topic in ("/xneck/joint_states", "/xneck/tensions", "/xneck/reference"):
        # It attaches while the run starts: most of the run's periods, none twice.
        check(counts[topic] >= 0.5 * duration_s * RATE_HZ, f"{topic}: {counts[topic]} messages in {duration_s} s")
    check(counts["/xneck/tool_pose"] == 0, "tool poses from a run without a flexible load")
    published = dict(report["published"])
    for topic in ("/xneck/joint_states", "/xneck/tensions", "/xneck/reference"):
        check(published[topic] == counts[topic], f"{topic}: published {published[topic]}, received {counts[topic]}")

    # The targets: 20 deg moved the arm, 1000 deg was refused and never applied.
    check(report["targets_forwarded"] == 2 and report["targets_malformed"] == 0, f"export report {report}")
    shaper = next(p for p in summary["processes"] if p["name"] == "shaper")["report"]
    check(shaper["targets_applied"] == 1 and shaper["targets_refused"] == 1, f"shaper report {shaper}")
    q_d = [float(r["q_d"]) for r in sorted(references.values(), key=lambda r: float(r["time_s"]))]
    check(abs(q_d[-1] - math.radians(GOOD_TARGET_DEG)) < 1e-12, f"final q_d {math.degrees(q_d[-1])} deg")
    check(max(q_d) <= math.radians(GOOD_TARGET_DEG) + 1e-12, f"largest q_d {math.degrees(max(q_d))} deg")
    last = max(states.values(), key=lambda r: float(r["sim_time_s"]))
    alpha2 = math.degrees(float(last["alpha_rad_2"]))
    check(abs(alpha2 - GOOD_TARGET_DEG) < 1.0, f"alpha_2 at the end {alpha2} deg, target {GOOD_TARGET_DEG}")

    for s in subscribers:
        s.undeclare()
    liveliness.undeclare()
    session.close()
    print(f"zenoh peer: {hashes_checked} type hash constants equal rosbags'; {len(found)} liveliness tokens; {counts} messages at <= {RATE_HZ} Hz equal to the CSV; "
          f"target {GOOD_TARGET_DEG} deg applied (alpha_2 {alpha2:.3f} deg at the end), "
          f"{BAD_TARGET_DEG} deg refused")


if __name__ == "__main__":
    main()
