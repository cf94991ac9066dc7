#!/usr/bin/env python3
"""A real ROS 2 peer (rclpy, Fast DDS) that stands in for the `ros2` CLI in tests.

Every subcommand prints JSON lines on stdout, each an object with a "kind":
  graph    -> {"kind": "graph", "nodes": [...], "topics": [...], "services": [...], ...}
  echo     -> {"kind": "matched", ...} then {"kind": "message", "data": {...}} per message
  call     -> {"kind": "response", "data": {...}, "wait_s": ..., "call_s": ...}
  param    -> {"kind": "param" | "param_set" | "param_list", ...}
  pub      -> {"kind": "matched", ...} then {"kind": "published", "count": N}
  serve    -> {"kind": "request", "data": {...}} per request served
A failure prints {"kind": "error", "error": "...", ...} and exits with status 1.

Everything waits for discovery first (a subscriber match, a service, a graph entity) because
DDS discovery takes a few seconds and an early message is simply lost. QoS everywhere is
reliable, volatile, keep-last 10, the ros2-client default the egtqc nodes use.

Run it with the environment described in tools/ros_peer/README.md (the Rust harness
egtqc_tests::RosPeer sets it up).
"""

import argparse
import array
import importlib
import json
import math
import os
import sys
import time


def emit(obj):
    print(json.dumps(obj, default=_json_default), flush=True)


def fail(message, **extra):
    emit({"kind": "error", "error": message, **extra})
    sys.exit(1)


def _json_default(value):
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


# --------------------------------------------------------------- types ---


def import_type(full_name):
    """`pkg/msg/Name` or `pkg/srv/Name` -> the rosidl-generated Python class."""
    parts = full_name.split("/")
    if len(parts) != 3 or parts[1] not in ("msg", "srv") or not parts[0] or not parts[2]:
        fail(f"type must look like pkg/msg/Name or pkg/srv/Name, got {full_name!r}")
    pkg, kind, name = parts
    try:
        module = importlib.import_module(f"{pkg}.{kind}")
    except ImportError as e:
        fail(f"cannot import {pkg}.{kind} for {full_name}: {e} (is the package on PYTHONPATH?)")
    cls = getattr(module, name, None)
    if cls is None:
        fail(f"{pkg}.{kind} has no type {name}")
    return cls


def _class_of(namespaced):
    """A rosidl_parser NamespacedType (e.g. std_msgs/msg/Header) -> its Python class."""
    module = importlib.import_module(".".join(namespaced.namespaces))
    return getattr(module, namespaced.name)


def _is_message(value):
    return hasattr(value, "get_fields_and_field_types")


def _plain(value):
    """A field value as JSON-friendly Python (non-finite floats become strings)."""
    if _is_message(value):
        return to_dict(value)
    if isinstance(value, float):
        return value if math.isfinite(value) else str(value)
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple, array.array)) or hasattr(value, "tolist"):
        items = value.tolist() if hasattr(value, "tolist") else list(value)
        return [_plain(v) for v in items]
    return value


def to_dict(msg):
    return {name: _plain(getattr(msg, name)) for name in msg.get_fields_and_field_types()}


def from_dict(cls, data):
    """Builds a `cls` from a JSON object; nested messages and sequences of them recurse."""
    from rosidl_parser.definition import AbstractNestedType, NamespacedType

    msg = cls()
    if data is None:
        return msg
    if not isinstance(data, dict):
        fail(f"{cls.__name__} needs a JSON object, got {data!r}")
    fields = list(cls.get_fields_and_field_types())
    slot_types = dict(zip(fields, cls.SLOT_TYPES))
    for name, value in data.items():
        if name not in slot_types:
            fail(f"{cls.__name__} has no field {name!r} (fields: {fields})")
        slot = slot_types[name]
        try:
            if isinstance(slot, NamespacedType):
                value = from_dict(_class_of(slot), value)
            elif isinstance(slot, AbstractNestedType) and isinstance(
                slot.value_type, NamespacedType
            ):
                elem = _class_of(slot.value_type)
                value = [from_dict(elem, v) for v in value]
            setattr(msg, name, value)
        except (TypeError, ValueError, AssertionError) as e:
            fail(f"bad value for {cls.__name__}.{name}: {value!r} ({e})")
    return msg


# ------------------------------------------------------------------ node ---


def qos():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=10,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


class Peer:
    def __init__(self, node_name):
        import rclpy

        self.rclpy = rclpy
        rclpy.init(args=None)
        self.node = rclpy.create_node(node_name)
        self.start = time.monotonic()

    def elapsed(self):
        return round(time.monotonic() - self.start, 3)

    def spin_until(self, done, timeout, step=0.05):
        """Spins until `done()` is true; returns whether it became true within `timeout`."""
        deadline = time.monotonic() + timeout
        while True:
            if done():
                return True
            if time.monotonic() >= deadline:
                return False
            self.rclpy.spin_once(self.node, timeout_sec=step)

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def publisher_count(node, sub, topic):
    if hasattr(sub, "get_publisher_count"):
        return sub.get_publisher_count()
    return node.count_publishers(topic)


def subscription_count(node, pub, topic):
    if hasattr(pub, "get_subscription_count"):
        return pub.get_subscription_count()
    return node.count_subscribers(topic)


# ---------------------------------------------------------- subcommands ---


def split_name_type(spec):
    name, _, type_name = spec.partition(":")
    return name, (type_name or None)


def qualify(name):
    return name if name.startswith("/") else "/" + name


def snapshot(peer):
    node = peer.node
    own = node.get_fully_qualified_name()
    nodes = []
    info = {}
    for name, ns in node.get_node_names_and_namespaces():
        full = (ns.rstrip("/") + "/" + name) if ns != "/" else "/" + name
        if full == own:
            continue
        nodes.append(full)
        try:
            info[full] = {
                "publishers": _names_types(
                    node.get_publisher_names_and_types_by_node(name, ns)
                ),
                "subscribers": _names_types(
                    node.get_subscriber_names_and_types_by_node(name, ns)
                ),
                "services": _names_types(node.get_service_names_and_types_by_node(name, ns)),
            }
        except Exception as e:  # the node may vanish between the two calls
            info[full] = {"error": str(e)}
    return {
        "self": own,
        "nodes": sorted(nodes),
        "topics": _names_types(node.get_topic_names_and_types()),
        "services": _names_types(node.get_service_names_and_types()),
        "node_info": info,
    }


def _names_types(pairs):
    return sorted(({"name": n, "types": list(t)} for n, t in pairs), key=lambda d: d["name"])


def _missing(graph, want_nodes, want_topics, want_services):
    missing = []
    for n in want_nodes:
        if qualify(n) not in graph["nodes"]:
            missing.append(f"node {qualify(n)}")
    for kind, wanted in (("topics", want_topics), ("services", want_services)):
        seen = {e["name"]: e["types"] for e in graph[kind]}
        for spec in wanted:
            name, type_name = split_name_type(spec)
            name = qualify(name)
            if name not in seen:
                missing.append(f"{kind[:-1]} {name}")
            elif type_name and type_name not in seen[name]:
                missing.append(f"{kind[:-1]} {name} of type {type_name} (seen {seen[name]})")
    return missing


def cmd_graph(peer, args):
    state = {}

    def done():
        state["graph"] = snapshot(peer)
        state["missing"] = _missing(state["graph"], args.wait_node, args.wait_topic, args.wait_service)
        return not state["missing"]

    ok = peer.spin_until(done, args.timeout, step=0.2)
    graph = state["graph"]
    if not ok:
        fail("graph entities not seen within the timeout", missing=state["missing"], seen=graph)
    # One more look after settling, so entities announced together all show.
    emit({"kind": "graph", "after_s": peer.elapsed(), **graph})


def cmd_echo(peer, args):
    cls = import_type(args.type)
    got = []
    sub = peer.node.create_subscription(cls, args.topic, lambda m: got.append(m), qos())
    if not peer.spin_until(lambda: publisher_count(peer.node, sub, args.topic) > 0, args.timeout):
        fail(f"no publisher of {args.topic} matched within {args.timeout} s")
    emit({"kind": "matched", "after_s": peer.elapsed()})
    printed = 0
    deadline_ok = peer.spin_until(lambda: len(got) >= args.count, args.timeout)
    for m in got[: args.count]:
        emit({"kind": "message", "data": to_dict(m)})
        printed += 1
    if not deadline_ok:
        fail(f"got {printed} of {args.count} messages on {args.topic} within {args.timeout} s")


def cmd_pub(peer, args):
    cls = import_type(args.type)
    msg = from_dict(cls, json.loads(args.json))
    pub = peer.node.create_publisher(cls, args.topic, qos())
    if not peer.spin_until(
        lambda: subscription_count(peer.node, pub, args.topic) > 0, args.timeout
    ):
        fail(f"no subscriber of {args.topic} matched within {args.timeout} s")
    emit({"kind": "matched", "after_s": peer.elapsed()})
    period = 1.0 / args.rate if args.rate > 0 else 0.0
    for i in range(args.count):
        pub.publish(msg)
        peer.spin_until(lambda: False, period if i + 1 < args.count else 0.0)
    # Reliable delivery needs the writer alive until the reader acknowledged.
    if hasattr(pub, "wait_for_all_acked"):
        from rclpy.duration import Duration

        pub.wait_for_all_acked(Duration(seconds=args.linger))
    else:
        peer.spin_until(lambda: False, args.linger)
    emit({"kind": "published", "count": args.count})


def cmd_call(peer, args):
    srv = import_type(args.type)
    request = from_dict(srv.Request, json.loads(args.json))
    client = peer.node.create_client(srv, args.service, qos_profile=qos())
    if not peer.spin_until(client.service_is_ready, args.timeout):
        fail(f"service {args.service} not available within {args.timeout} s")
    wait_s = peer.elapsed()
    t0 = time.monotonic()
    future = client.call_async(request)
    if not peer.spin_until(future.done, args.timeout):
        fail(f"service {args.service} did not answer within {args.timeout} s", wait_s=wait_s)
    emit(
        {
            "kind": "response",
            "data": to_dict(future.result()),
            "wait_s": wait_s,
            "call_s": round(time.monotonic() - t0, 4),
        }
    )


def cmd_bench_call(peer, args):
    """Round-trip latency of a service, as an rclpy client sees it: N sequential calls after
    `--warmup` untimed ones, each spun until its future is done (no sleep between)."""
    srv = import_type(args.type)
    request = from_dict(srv.Request, json.loads(args.json))
    client = peer.node.create_client(srv, args.service, qos_profile=qos())
    if not peer.spin_until(client.service_is_ready, args.timeout):
        fail(f"service {args.service} not available within {args.timeout} s")
    samples = []
    for i in range(args.warmup + args.count):
        t0 = time.perf_counter()
        future = client.call_async(request)
        deadline = t0 + args.timeout
        while not future.done():
            if time.perf_counter() > deadline:
                fail(f"call {i} did not answer within {args.timeout} s")
            peer.rclpy.spin_once(peer.node, timeout_sec=0.001)
        if i >= args.warmup:
            samples.append(time.perf_counter() - t0)
    samples.sort()

    def pick(q):
        return samples[min(len(samples) - 1, round((len(samples) - 1) * q))] * 1e3

    emit({"kind": "latency", "calls": len(samples), "p50_ms": pick(0.5), "p99_ms": pick(0.99),
          "max_ms": samples[-1] * 1e3, "mean_ms": sum(samples) / len(samples) * 1e3})


def cmd_serve(peer, args):
    srv = import_type(args.type)
    response_data = json.loads(args.json)
    served = []

    def handle(request, response):
        served.append(to_dict(request))
        emit({"kind": "request", "data": served[-1]})
        return from_dict(srv.Response, response_data)

    peer.node.create_service(srv, args.service, handle, qos_profile=qos())
    emit({"kind": "serving", "service": args.service})
    if not peer.spin_until(lambda: len(served) >= args.count, args.timeout):
        fail(f"served {len(served)} of {args.count} requests within {args.timeout} s")
    # Let the last response go out before the node is destroyed.
    peer.spin_until(lambda: False, 0.5)


# ------------------------------------------------------------ parameters ---

PARAM_TYPES = {
    1: "bool",
    2: "integer",
    3: "double",
    4: "string",
    5: "byte_array",
    6: "bool_array",
    7: "integer_array",
    8: "double_array",
    9: "string_array",
}
VALUE_FIELDS = {
    1: "bool_value",
    2: "integer_value",
    3: "double_value",
    4: "string_value",
    5: "byte_array_value",
    6: "bool_array_value",
    7: "integer_array_value",
    8: "double_array_value",
    9: "string_array_value",
}


def value_to_json(pv):
    if pv.type == 0:
        return {"type": "not_set", "value": None}
    return {"type": PARAM_TYPES[pv.type], "value": _plain(getattr(pv, VALUE_FIELDS[pv.type]))}


def json_to_value(value, forced_type):
    from rcl_interfaces.msg import ParameterValue

    pv = ParameterValue()
    if forced_type:
        codes = {v: k for k, v in PARAM_TYPES.items()}
        if forced_type not in codes:
            fail(f"--type must be one of {sorted(codes)}, got {forced_type!r}")
        code = codes[forced_type]
        if code == 3:
            value = float(value)
        elif code == 8:
            value = [float(v) for v in value]
    elif isinstance(value, bool):
        code = 1
    elif isinstance(value, int):
        code = 2
    elif isinstance(value, float):
        code = 3
    elif isinstance(value, str):
        code = 4
    elif isinstance(value, list) and value and all(isinstance(v, bool) for v in value):
        code = 6
    elif isinstance(value, list) and value and all(isinstance(v, int) for v in value):
        code = 7
    elif isinstance(value, list) and value and all(isinstance(v, (int, float)) for v in value):
        code, value = 8, [float(v) for v in value]
    elif isinstance(value, list) and all(isinstance(v, str) for v in value):
        code = 9
    else:
        fail(f"cannot tell the parameter type of {value!r}; pass --type")
    pv.type = code
    setattr(pv, VALUE_FIELDS[code], value)
    return pv


# A parameter call is resent when no reply came within this many seconds. `service_is_ready`
# only says the server's request reader has matched the client; the server's reply writer
# may not have matched the client's reply reader yet, and a reply written before that match
# is never delivered (volatile durability): the call then waits forever. Parameter calls are
# idempotent (list, get, set to one value), so sending the request again is safe; other calls
# (reset, save_checkpoint) are not resent.
PARAM_RESEND_S = 4.0


def _param_call(peer, node_name, service, srv, request, timeout):
    name = qualify(node_name).rstrip("/") + "/" + service
    client = peer.node.create_client(srv, name, qos_profile=qos())
    if not peer.spin_until(client.service_is_ready, timeout):
        fail(f"parameter service {name} not available within {timeout} s")
    deadline = time.monotonic() + timeout
    futures = []
    while True:
        futures.append(client.call_async(request))
        left = deadline - time.monotonic()
        if peer.spin_until(lambda: any(f.done() for f in futures), min(PARAM_RESEND_S, max(left, 0.0))):
            return next(f for f in futures if f.done()).result()
        if time.monotonic() >= deadline:
            fail(f"parameter service {name} did not answer within {timeout} s ({len(futures)} requests sent)")


def cmd_param(peer, args):
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters

    if args.action == "list":
        req = ListParameters.Request()
        res = _param_call(peer, args.node, "list_parameters", ListParameters, req, args.timeout)
        emit({"kind": "param_list", "names": sorted(res.result.names)})
    elif args.action == "get":
        if not args.name:
            fail("param get needs NODE NAME")
        req = GetParameters.Request(names=[args.name])
        res = _param_call(peer, args.node, "get_parameters", GetParameters, req, args.timeout)
        if len(res.values) != 1:
            fail(f"get_parameters returned {len(res.values)} values for one name")
        emit({"kind": "param", "name": args.name, **value_to_json(res.values[0])})
    else:
        if not args.name or args.value is None:
            fail("param set needs NODE NAME VALUE")
        try:
            value = json.loads(args.value)
        except json.JSONDecodeError:
            value = args.value  # a bare word is a string, as with `ros2 param set`
        param = Parameter(name=args.name, value=json_to_value(value, args.type))
        req = SetParameters.Request(parameters=[param])
        res = _param_call(peer, args.node, "set_parameters", SetParameters, req, args.timeout)
        if len(res.results) != 1:
            fail(f"set_parameters returned {len(res.results)} results for one parameter")
        r = res.results[0]
        emit({"kind": "param_set", "name": args.name, "successful": r.successful, "reason": r.reason})


# ------------------------------------------------------------------- cli ---


def parser():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--node-name", default=f"egtqc_ros_peer_{os.getpid()}")
    sub = p.add_subparsers(dest="command", required=True)

    g = sub.add_parser("graph", help="wait for nodes/topics/services, print the graph")
    g.add_argument("--wait-node", action="append", default=[], metavar="NAME")
    g.add_argument("--wait-topic", action="append", default=[], metavar="NAME[:TYPE]")
    g.add_argument("--wait-service", action="append", default=[], metavar="NAME[:TYPE]")
    g.add_argument("--timeout", type=float, default=10.0)
    g.set_defaults(run=cmd_graph)

    e = sub.add_parser("echo", help="print N messages of a topic")
    e.add_argument("topic")
    e.add_argument("type")
    e.add_argument("--count", type=int, default=1)
    e.add_argument("--timeout", type=float, default=10.0)
    e.set_defaults(run=cmd_echo)

    c = sub.add_parser("call", help="call a service once")
    c.add_argument("service")
    c.add_argument("type")
    c.add_argument("json", nargs="?", default="{}")
    c.add_argument("--timeout", type=float, default=10.0)
    c.set_defaults(run=cmd_call)

    b = sub.add_parser("bench-call", help="time N sequential calls of a service")
    b.add_argument("service")
    b.add_argument("type")
    b.add_argument("json", nargs="?", default="{}")
    b.add_argument("--count", type=int, default=500)
    b.add_argument("--warmup", type=int, default=20)
    b.add_argument("--timeout", type=float, default=20.0)
    b.set_defaults(run=cmd_bench_call)

    s = sub.add_parser("serve", help="answer N requests with a fixed response")
    s.add_argument("service")
    s.add_argument("type")
    s.add_argument("json", nargs="?", default="{}")
    s.add_argument("--count", type=int, default=1)
    s.add_argument("--timeout", type=float, default=10.0)
    s.set_defaults(run=cmd_serve)

    u = sub.add_parser("pub", help="publish a message N times once a subscriber matched")
    u.add_argument("topic")
    u.add_argument("type")
    u.add_argument("json")
    u.add_argument("--rate", type=float, default=10.0)
    u.add_argument("--count", type=int, default=1)
    u.add_argument("--timeout", type=float, default=10.0)
    u.add_argument("--linger", type=float, default=2.0, help="max s to wait for acks")
    u.set_defaults(run=cmd_pub)

    m = sub.add_parser("param", help="get/set/list parameters of a node")
    m.add_argument("action", choices=["get", "set", "list"])
    m.add_argument("node")
    m.add_argument("name", nargs="?")
    m.add_argument("value", nargs="?")
    m.add_argument("--type", help="force the parameter type of set (e.g. double)")
    m.add_argument("--timeout", type=float, default=10.0)
    m.set_defaults(run=cmd_param)
    return p


def main():
    args = parser().parse_args()
    try:
        peer = Peer(args.node_name)
    except Exception as e:
        fail(f"rclpy could not start: {e}")
    try:
        args.run(peer, args)
    except SystemExit:
        peer.close()
        raise
    except Exception as e:
        peer.close()
        fail(f"{type(e).__name__}: {e}")
    # Done, and everything is printed. Leave without tearing rclpy down: Fast DDS can crash
    # (SIGSEGV) when a subscription is destroyed while samples are still arriving, which
    # happened once in CI after `echo` had printed every message. The OS frees it all.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
