#!/usr/bin/env python3
"""Writes `ardusub-humble/`: the real ArduSub RAW_IMU log (../real/ardusub_imu.csv) as the
ROS 2 bag a Humble system records: SQLite3 storage with rosbag2 Humble's tables (topics and
messages, no schema or message_definitions table, `timestamp_idx`), metadata.yaml version 5,
split in two files, CDR serialized by rosbags' ROS2_HUMBLE type store (an implementation
independent of driftfuse). A rerun writes byte-identical files.

    python3 -m venv v && v/bin/pip install rosbags==0.10.9 numpy==2.4.6
    v/bin/python make_humble_bag.py
"""
import csv
import hashlib
import os
import sqlite3
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

HERE = Path(__file__).resolve().parent
CSV = HERE.parent / "real" / "ardusub_imu.csv"
OUT = HERE / "ardusub-humble"
# QoS as Humble's recorder stores it for a sensor topic (yaml text, metadata version 5).
QOS = ("- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 9223372036\n"
       "    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n"
       "  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n"
       "  avoid_ros_namespace_conventions: false")
# The log's first row, 2023-05-04T17:15:41.055Z, as ns since the epoch.
T0_NS = 1683220541055000000
TOPICS = [  # (id, name, type)
    (1, "/imu/data", "sensor_msgs/msg/Imu"),
    (2, "/imu/temperature", "sensor_msgs/msg/Temperature"),
    (3, "/rosout", "rcl_interfaces/msg/Log"),
]
HUMBLE_DDL = [
    "CREATE TABLE topics(id INTEGER PRIMARY KEY,name TEXT NOT NULL,type TEXT NOT NULL,"
    "serialization_format TEXT NOT NULL,offered_qos_profiles TEXT NOT NULL);",
    "CREATE TABLE messages(id INTEGER PRIMARY KEY,topic_id INTEGER NOT NULL,"
    "timestamp INTEGER NOT NULL, data BLOB NOT NULL);",
    "CREATE INDEX timestamp_idx ON messages (timestamp ASC);",
]


def messages():
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Time = T["builtin_interfaces/msg/Time"]
    Header = T["std_msgs/msg/Header"]
    cov = np.zeros(9, dtype=np.float64)
    rows = list(csv.DictReader(open(CSV, newline="")))
    out = []  # (timestamp_ns, topic_id, bytes)
    for i, r in enumerate(rows):
        stamp_ns = T0_NS + round(float(r["t_s"]) * 1e9)
        # The recorder receives each message a little after its stamp.
        recv_ns = stamp_ns + 1_500_000 + (i % 3) * 400_000
        h = Header(stamp=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id="imu_link")
        gyro = [int(r[f"gyro_{a}_mrad_s"]) * 1e-3 for a in "xyz"]  # rad/s, REP 145
        imu = T["sensor_msgs/msg/Imu"](
            header=h,
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=np.array([-1.0] + [0.0] * 8),
            angular_velocity=T["geometry_msgs/msg/Vector3"](x=gyro[0], y=gyro[1], z=gyro[2]),
            angular_velocity_covariance=cov,
            linear_acceleration=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=9.80665),
            linear_acceleration_covariance=cov,
        )
        out.append((recv_ns, 1, bytes(ts.serialize_cdr(imu, "sensor_msgs/msg/Imu"))))
        if i % 2 == 0:  # the thermometer at half the rate
            temp = T["sensor_msgs/msg/Temperature"](header=h, temperature=float(r["temp_c"]), variance=0.0)
            out.append((recv_ns + 200_000, 2, bytes(ts.serialize_cdr(temp, "sensor_msgs/msg/Temperature"))))
        if i % 100 == 0:  # a log line now and then: a type driftfuse has no built-in definition of
            log = T["rcl_interfaces/msg/Log"](stamp=h.stamp, level=20, name="imu_node",
                                              msg=f"row {i}", file="imu.cpp", function="spin", line=42)
            out.append((recv_ns + 300_000, 3, bytes(ts.serialize_cdr(log, "rcl_interfaces/msg/Log"))))
    out.sort(key=lambda m: m[0])
    return out


def write_db(path, msgs):
    if path.exists():
        path.unlink()
    db = sqlite3.connect(path)
    for stmt in HUMBLE_DDL:
        db.execute(stmt)
    for tid, name, ty in TOPICS:
        db.execute("INSERT INTO topics (id, name, type, serialization_format, offered_qos_profiles) "
                   "VALUES (?, ?, ?, ?, ?)", (tid, name, ty, "cdr", QOS))
    db.executemany("INSERT INTO messages (timestamp, topic_id, data) VALUES (?, ?, ?)", msgs)
    db.commit()
    db.execute("VACUUM")
    db.close()


def metadata(files):
    lines = ["rosbag2_bagfile_information:", "  version: 5", "  storage_identifier: sqlite3"]
    allm = [m for _, ms in files for m in ms]
    start, end = allm[0][0], allm[-1][0]
    lines += ["  duration:", f"    nanoseconds: {end - start}", "  starting_time:",
              f"    nanoseconds_since_epoch: {start}", f"  message_count: {len(allm)}",
              "  topics_with_message_count:"]
    for tid, name, ty in TOPICS:
        n = sum(1 for m in allm if m[1] == tid)
        qos = QOS.replace("\n", "\\n")
        lines += ["    - topic_metadata:", f"        name: {name}", f"        type: {ty}",
                  "        serialization_format: cdr", f'        offered_qos_profiles: "{qos}"',
                  f"      message_count: {n}"]
    lines += ['  compression_format: ""', '  compression_mode: ""', "  relative_file_paths:"]
    lines += [f"    - {f}" for f, _ in files]
    lines += ["  files:"]
    for f, ms in files:
        lines += [f"    - path: {f}", "      starting_time:",
                  f"        nanoseconds_since_epoch: {ms[0][0]}", "      duration:",
                  f"        nanoseconds: {ms[-1][0] - ms[0][0]}", f"      message_count: {len(ms)}"]
    return "\n".join(lines)


def main():
    OUT.mkdir(exist_ok=True)
    msgs = messages()
    half = len(msgs) // 2
    files = [("ardusub-humble_0.db3", msgs[:half]), ("ardusub-humble_1.db3", msgs[half:])]
    for f, ms in files:
        write_db(OUT / f, ms)
    (OUT / "metadata.yaml").write_text(metadata(files))
    for p in sorted(OUT.iterdir()):
        print(p.name, os.path.getsize(p), hashlib.sha256(p.read_bytes()).hexdigest())


if __name__ == "__main__":
    main()
