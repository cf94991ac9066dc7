"""Reads an egtqc bag folder with two independent Python readers and prints counts as JSON.

1. rosbags.highlevel.AnyReader: our egtqc_msgs types (and any other type rosbags does not
   ship) are registered from the schema text stored in the bag, so this checks that the
   schema text is valid ros2msg and matches the CDR bytes.
2. mcap_ros2.reader.read_ros2_messages: decodes every message from the MCAP's own schemas.

Usage: check_bag.py BAG_DIR  ->  {"rosbags": {...}, "mcap_ros2": {...}}
"""

import json
import sys
from pathlib import Path

from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore


def split_schema(type_name, text):
    """ros2msg schema text -> {type: definition} for the main type and each MSG: section."""
    types = {}
    current, body = type_name, []
    for line in text.splitlines():
        if line.startswith("====") and set(line.strip()) == {"="}:
            types[current] = "\n".join(body)
            current, body = None, []
            continue
        if current is None and line.startswith("MSG: "):
            pkg, name = line[5:].strip().split("/")[-2:] if line.count("/") else ("", line[5:])
            current = f"{pkg}/msg/{name}"
            continue
        body.append(line)
    if current is not None:
        types[current] = "\n".join(body)
    return types


def summarise(value):
    """A few plain values of a decoded message, for the Rust test to compare."""
    out = {}
    for key in ("step", "reward", "episode", "position", "gamma_h", "data"):
        v = getattr(value, key, None)
        if v is None:
            continue
        if hasattr(v, "tolist"):
            v = v.tolist()
        out[key] = v if isinstance(v, (int, float, bool, str, list)) else str(v)
    return out


def with_rosbags(bag):
    store = get_typestore(Stores.ROS2_JAZZY)
    counts, first = {}, {}
    with AnyReader([bag], default_typestore=store) as reader:
        add = {}
        for conn in reader.connections:
            if conn.msgtype not in store.types:
                for name, text in split_schema(conn.msgtype, conn.msgdef.data).items():
                    if name not in store.types:
                        add.update(get_types_from_msg(text, name))
        store.register(add)
        for conn, _t, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            first.setdefault(conn.topic, summarise(msg))
    return {"counts": counts, "first": first}


def with_mcap_ros2(bag):
    counts, first = {}, {}
    for path in sorted(Path(bag).glob("*.mcap")):
        for m in read_ros2_messages(str(path)):
            topic = m.channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            first.setdefault(topic, summarise(m.ros_msg))
    return {"counts": counts, "first": first}


def main():
    bag = Path(sys.argv[1])
    print(json.dumps({"rosbags": with_rosbags(bag), "mcap_ros2": with_mcap_ros2(bag)}))


if __name__ == "__main__":
    main()
