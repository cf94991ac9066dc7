"""Reads a sim_bridge bag with rosbags and prints its scene topics as JSON.

The messages are decoded with rosbags' own ROS 2 Kilted types (not the schema text in the
bag), so this checks that our CDR is the real tf2_msgs / visualization_msgs layout; the
schema text in the bag is parsed too and compared with those types field by field.

Usage: scene_bag.py BAG_DIR  ->  {"tf": [...], "markers": [...], "stamps": {...}, ...}
"""

import json
import sys
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

SCENE_TYPES = ("tf2_msgs/msg/TFMessage", "visualization_msgs/msg/MarkerArray")


def sections(type_name, text):
    """ros2msg schema text -> {type: definition} for the main type and each MSG: section."""
    out, current, body = {}, type_name, []
    for line in text.splitlines():
        if line.startswith("====") and set(line.strip()) == {"="}:
            out[current] = "\n".join(body)
            current, body = None, []
        elif current is None and line.startswith("MSG: "):
            pkg, name = line[5:].strip().split("/")
            current = f"{pkg}/msg/{name}"
        else:
            body.append(line)
    out[current] = "\n".join(body)
    return out


def schema_agrees(store, type_name, text):
    """Whether every type in the bag's schema text has the store's fields."""
    for name, definition in sections(type_name, text).items():
        ours = get_types_from_msg(definition, name)[name]
        if list(ours[1]) != list(store.fielddefs[name][1]):
            return f"{name}: {ours[1]} != {store.fielddefs[name][1]}"
    return True


def stamp(header):
    return [header.stamp.sec, header.stamp.nanosec]


def transforms(msg):
    return [
        [
            t.header.frame_id,
            t.child_frame_id,
            *stamp(t.header),
            t.transform.translation.x,
            t.transform.translation.y,
            t.transform.translation.z,
            t.transform.rotation.x,
            t.transform.rotation.y,
            t.transform.rotation.z,
            t.transform.rotation.w,
        ]
        for t in msg.transforms
    ]


def markers(msg):
    return [
        [
            m.ns,
            m.id,
            m.type,
            m.action,
            m.header.frame_id,
            *stamp(m.header),
            m.pose.position.x,
            m.pose.position.y,
            m.pose.position.z,
            m.pose.orientation.x,
            m.pose.orientation.y,
            m.pose.orientation.z,
            m.pose.orientation.w,
            m.scale.x,
            m.scale.y,
            m.scale.z,
            float(m.color.r),
            float(m.color.g),
            float(m.color.b),
            float(m.color.a),
            bool(m.frame_locked),
        ]
        for m in msg.markers
    ]


def main():
    store = get_typestore(Stores.ROS2_KILTED)
    out = {"tf": [], "markers": [], "stamps": {}, "schemas": {}, "durability": {}}
    with AnyReader([Path(sys.argv[1])], default_typestore=store) as reader:
        for conn in reader.connections:
            if conn.msgtype in SCENE_TYPES:
                out["schemas"][conn.topic] = schema_agrees(store, conn.msgtype, conn.msgdef.data)
                out["durability"][conn.topic] = [
                    int(q.durability.value) for q in conn.ext.offered_qos_profiles
                ]
        for conn, _t, raw in reader.messages():
            if conn.msgtype not in store.types:
                continue
            msg = store.deserialize_cdr(raw, conn.msgtype)
            if conn.msgtype == SCENE_TYPES[0]:
                out["tf"].append(transforms(msg))
            elif conn.msgtype == SCENE_TYPES[1]:
                out["markers"].append(markers(msg))
            elif conn.msgtype in ("sensor_msgs/msg/JointState", "rosgraph_msgs/msg/Clock"):
                t = msg.header.stamp if hasattr(msg, "header") else msg.clock
                out["stamps"].setdefault(conn.topic, []).append([t.sec, t.nanosec])
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
