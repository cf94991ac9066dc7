#!/usr/bin/env python3
"""Drives egtqc_policy and sim_bridge through their lifecycle with the lifecycle_msgs
services, as `ros2 lifecycle` or a lifecycle manager would, and reports what each node said
and published at every step. One rclpy process does the whole scenario, so discovery is paid
once; the Rust test (tests/tests/lifecycle.rs) checks the report.

Both nodes must run with `-p autostart:=false`; the policy's `checkpoint` parameter must point
at a folder that does not exist (the first configure must fail), and --checkpoint names a
good one. Prints JSON lines like peer.py:
  {"kind": "step", "name": ..., ...}  one per step of the scenario
  {"kind": "events", "node": ..., "events": [...]}  every transition_event seen
  {"kind": "done"}
A failure prints {"kind": "error", ...} and exits with status 1.
"""

import argparse
import os
import sys
import time

from peer import Peer, emit, fail, to_dict


def parse():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--policy", default="/egtqc_policy")
    p.add_argument("--bridge", default="/sim_bridge")
    p.add_argument("--checkpoint", required=True, help="a checkpoint that loads")
    p.add_argument("--timeout", type=float, default=20.0)
    p.add_argument("--window", type=float, default=1.2, help="s to watch topics per step")
    return p.parse_args()


def reliable(depth):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


class Scenario:
    def __init__(self, peer, args):
        from diagnostic_msgs.msg import DiagnosticArray
        from egtqc_msgs.msg import Observation
        from lifecycle_msgs.msg import TransitionEvent
        from std_msgs.msg import Float64MultiArray

        self.peer, self.args = peer, args
        self.node = peer.node
        self.events = {args.policy: [], args.bridge: []}
        self.commands = []  # (receipt time, data)
        self.observations = []  # receipt times
        self.diagnostics = []  # (receipt time, status dicts)
        self.clients = {}
        now = time.monotonic
        for name in self.events:
            self.node.create_subscription(
                TransitionEvent,
                f"{name}/transition_event",
                lambda m, name=name: self.events[name].append(to_dict(m)),
                reliable(100),
            )
        self.node.create_subscription(
            Float64MultiArray,
            "/sim_bridge/commands",
            lambda m: self.commands.append((now(), list(m.data))),
            reliable(1000),
        )
        self.node.create_subscription(
            Observation,
            "/sim_bridge/observation",
            lambda m: self.observations.append(now()),
            reliable(1000),
        )
        self.node.create_subscription(
            DiagnosticArray,
            "/diagnostics",
            lambda m: self.diagnostics.append((now(), [to_dict(s) for s in m.status])),
            reliable(100),
        )

    def client(self, node, service, srv):
        key = (node, service)
        if key not in self.clients:
            c = self.node.create_client(srv, f"{node}/{service}", qos_profile=reliable(10))
            if not self.peer.spin_until(c.service_is_ready, self.args.timeout):
                fail(f"service {node}/{service} not available within {self.args.timeout} s")
            self.clients[key] = c
        return self.clients[key]

    def call(self, node, service, srv, request):
        future = self.client(node, service, srv).call_async(request)
        if not self.peer.spin_until(future.done, self.args.timeout):
            fail(f"{node}/{service} did not answer within {self.args.timeout} s")
        return future.result()

    def state(self, node):
        from lifecycle_msgs.srv import GetState

        s = self.call(node, "get_state", GetState, GetState.Request()).current_state
        return {"id": s.id, "label": s.label}

    def change(self, node, transition_id=0, label=""):
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        req = ChangeState.Request(transition=Transition(id=transition_id, label=label))
        ok = self.call(node, "change_state", ChangeState, req).success
        return {"success": ok, "state": self.state(node)}

    def transitions(self, node, service):
        from lifecycle_msgs.srv import GetAvailableTransitions

        res = self.call(node, service, GetAvailableTransitions, GetAvailableTransitions.Request())
        return [
            [t.transition.id, t.transition.label, t.start_state.label, t.goal_state.label]
            for t in res.available_transitions
        ]

    def states(self, node):
        from lifecycle_msgs.srv import GetAvailableStates

        res = self.call(node, "get_available_states", GetAvailableStates,
                        GetAvailableStates.Request())
        return [[s.id, s.label] for s in res.available_states]

    def set_checkpoint(self, value):
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
        req = SetParameters.Request(parameters=[Parameter(name="checkpoint", value=pv)])
        r = self.call(self.args.policy, "set_parameters", SetParameters, req).results[0]
        return {"successful": r.successful, "reason": r.reason}

    def get_action(self):
        from egtqc_msgs.srv import GetAction

        req = GetAction.Request(observation=[1.0, 0.0, 0.0], desired_goal=[], deterministic=True)
        r = self.call(self.args.policy, "get_action", GetAction, req)
        return {"success": r.success, "message": r.message}

    def mark(self):
        """Now, and how much arrived so far: where a later `watch` starts counting."""
        return time.monotonic(), len(self.commands), len(self.observations)

    def watch(self, seconds, mark=None):
        """Spins for `seconds`; returns what arrived since `mark` (default: now), with times
        relative to it."""
        t0, c0, o0 = mark or self.mark()
        self.peer.spin_until(lambda: False, seconds, step=0.01)
        return {
            "commands": [[round(t - t0, 3), d] for t, d in self.commands[c0:]],
            "observations": [round(t - t0, 3) for t in self.observations[o0:]],
        }

    def wait_matched(self):
        """Waits until the topic publishers are discovered (an early message is lost)."""
        topics = [f"{n}/transition_event" for n in self.events]
        topics += ["/sim_bridge/commands", "/sim_bridge/observation", "/diagnostics"]

        def matched():
            return all(self.node.count_publishers(t) > 0 for t in topics)

        if not self.peer.spin_until(matched, self.args.timeout, step=0.1):
            fail("topic publishers not discovered", topics=topics)


def step(name, **data):
    emit({"kind": "step", "name": name, **data})


def lifecycle_diagnostics(scenario, since):
    return [
        s for t, statuses in scenario.diagnostics if t >= since
        for s in statuses if s["name"] == "egtqc_policy: lifecycle"
    ]


def run(s, args):
    pol, br = args.policy, args.bridge
    s.wait_matched()
    step("start", policy=s.state(pol), bridge=s.state(br), states=s.states(pol),
         available=s.transitions(pol, "get_available_transitions"),
         graph=s.transitions(pol, "get_transition_graph"),
         bridge_graph=s.transitions(br, "get_transition_graph"),
         get_action=s.get_action())
    step("activate_unconfigured", policy=s.change(pol, 3), bridge=s.change(br, label="activate"),
         **s.watch(args.window / 2))

    t = time.monotonic()
    failed = s.change(pol, label="configure")
    s.peer.spin_until(lambda: any("configure failed" in d["message"]
                                  for d in lifecycle_diagnostics(s, t)), 3.0)
    step("configure_missing", policy=failed, diagnostics=lifecycle_diagnostics(s, t))

    step("set_checkpoint", result=s.set_checkpoint(args.checkpoint))
    configured = {"policy": s.change(pol, 1), "bridge": s.change(br, 1)}
    step("configure", **configured, locked=s.set_checkpoint("/elsewhere"),
         get_action=s.get_action(), available=s.transitions(pol, "get_available_transitions"),
         **s.watch(args.window))

    activated = {"bridge": s.change(br, 3), "policy": s.change(pol, label="activate")}
    step("activate", **activated, get_action=s.get_action(), **s.watch(args.window))

    mark = s.mark()
    deactivated = s.change(pol, 4)
    answered = round(time.monotonic() - mark[0], 3)
    step("deactivate_policy", policy=deactivated, answered_s=answered,
         **s.watch(args.window, mark))

    mark = s.mark()
    deactivated = s.change(br, label="deactivate")
    answered = round(time.monotonic() - mark[0], 3)
    step("deactivate_bridge", bridge=deactivated, answered_s=answered,
         **s.watch(args.window, mark))

    cleaned = {"policy": s.change(pol, label="cleanup"), "bridge": s.change(br, 2)}
    step("cleanup", **cleaned, unlocked=s.set_checkpoint(args.checkpoint),
         get_action=s.get_action())

    shut = {"policy": s.change(pol, label="shutdown"), "bridge": s.change(br, 5)}
    step("shutdown", **shut, again=s.change(pol, 1),
         available=s.transitions(pol, "get_available_transitions"), **s.watch(args.window / 2))

    # Events published with the last responses may still be on their way.
    s.peer.spin_until(lambda: False, 0.3)
    for name, events in s.events.items():
        emit({"kind": "events", "node": name, "events": events})


def main():
    args = parse()
    try:
        peer = Peer(f"egtqc_lifecycle_peer_{os.getpid()}")
    except Exception as e:
        fail(f"rclpy could not start: {e}")
    try:
        run(Scenario(peer, args), args)
    except SystemExit:
        raise
    except Exception as e:
        fail(f"{type(e).__name__}: {e}")
    emit({"kind": "done"})
    # As peer.py: leave without tearing Fast DDS down.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
