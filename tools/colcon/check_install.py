"""Checks a colcon install tree of this repository the way ROS 2 tools see it.

Run with the rclpy venv's Python (.cache/venvs/ros) after sourcing the install's setup.bash:

    python tools/colcon/check_install.py INSTALL_BASE LAUNCH_FILE...

ament_index_python answers from AMENT_PREFIX_PATH, as `ros2 run` / `ros2 launch` do. Checked:
every package is registered in the ament index of a prefix inside INSTALL_BASE and has its
package.xml in share/<pkg>/; egtqc_msgs has its generated interfaces (registered with
rosidl_interfaces, importable from Python, with typesupport libraries); every executable sits at
<prefix>/lib/<pkg>/<exec> and is executable; the launch files are installed in
share/egtqc/launch/, the same set as LAUNCH_FILE..., and every node they start names a
pkg/exec pair that resolves that way. Prints one JSON object on success; exits 1 with the list
of failures otherwise. tests/tests/colcon.rs runs it.
"""

import json
import os
import sys

import yaml
from ament_index_python.packages import (
    PackageNotFoundError,
    get_package_prefix,
    get_package_share_directory,
    get_packages_with_prefixes,
)
from ament_index_python.resources import get_resource

PACKAGES = ["egtqc_msgs", "egtqc_node", "sim_bridge", "egtqc"]
EXECUTABLES = [
    ("egtqc_node", "egtqc_node"),
    ("egtqc_node", "egtqc_learner"),
    ("sim_bridge", "sim_bridge"),
    ("egtqc", "egtqc"),
]
INTERFACES = [
    "msg/Observation.msg",
    "msg/LearnerStatus.msg",
    "msg/Experience.msg",
    "msg/PolicyWeights.msg",
    "srv/GetAction.srv",
]
LAUNCH_PACKAGE = "egtqc"


def launch_nodes(path):
    """The (pkg, exec) pairs of the `node:` entries of a YAML launch file, includes skipped."""
    with open(path, encoding="utf-8") as f:
        doc = yaml.safe_load(f)
    pairs = []
    for entry in doc.get("launch", []):
        node = entry.get("node") if isinstance(entry, dict) else None
        if node is not None:
            pairs.append((node.get("pkg"), node.get("exec")))
    return pairs


def executable(pkg, name):
    """<prefix of pkg>/lib/<pkg>/<name>, as ros2 run resolves it; None for no such package."""
    try:
        return os.path.join(get_package_prefix(pkg), "lib", pkg, name)
    except PackageNotFoundError:
        return None


def check(install_base, launch_sources, failures):
    install_base = os.path.realpath(install_base)
    registered = get_packages_with_prefixes()
    prefixes = {}
    for pkg in PACKAGES:
        prefix = registered.get(pkg)
        if prefix is None:
            failures.append(f"{pkg}: not in the ament index of AMENT_PREFIX_PATH")
            continue
        prefixes[pkg] = prefix
        if not os.path.realpath(prefix).startswith(install_base + os.sep):
            failures.append(f"{pkg}: registered by {prefix}, outside {install_base}")
        share = get_package_share_directory(pkg)
        if not os.path.isfile(os.path.join(share, "package.xml")):
            failures.append(f"{pkg}: no package.xml in {share}")

    interfaces, _ = get_resource("rosidl_interfaces", "egtqc_msgs")
    listed = interfaces.split("\n")
    for name in INTERFACES:
        if name not in listed:
            failures.append(f"egtqc_msgs: rosidl_interfaces lacks {name} (has {listed})")
    from egtqc_msgs.msg import LearnerStatus, Observation  # noqa: F401 (generated code)
    from egtqc_msgs.srv import GetAction

    GetAction.Request()
    observation = Observation()
    msgs_lib = os.path.join(get_package_prefix("egtqc_msgs"), "lib")
    typesupport = sorted(f for f in os.listdir(msgs_lib) if f.endswith(".so"))
    if not any("rosidl_typesupport_c" in f for f in typesupport):
        failures.append(f"egtqc_msgs: no typesupport library in {msgs_lib} ({typesupport})")

    executables = {}
    for pkg, name in EXECUTABLES:
        path = executable(pkg, name)
        executables[f"{pkg}/{name}"] = path
        if not (path and os.path.isfile(path) and os.access(path, os.X_OK)):
            failures.append(f"{pkg}: {path} is not an executable file")

    launch_dir = os.path.join(prefixes.get(LAUNCH_PACKAGE, ""), "share", LAUNCH_PACKAGE, "launch")
    installed = sorted(os.listdir(launch_dir)) if os.path.isdir(launch_dir) else []
    wanted = sorted(os.path.basename(p) for p in launch_sources)
    if installed != wanted:
        failures.append(f"{launch_dir} holds {installed}, expected {wanted}")
    nodes = {}
    for name in installed:
        for pkg, exe in launch_nodes(os.path.join(launch_dir, name)):
            nodes.setdefault(name, []).append(f"{pkg}/{exe}")
            if pkg not in registered:
                failures.append(f"{name}: pkg {pkg!r} is no installed package")
                continue
            path = executable(pkg, exe)
            if not (path and os.access(path, os.X_OK)):
                failures.append(f"{name}: pkg {pkg!r} exec {exe!r} -> {path} is missing")
        if name not in nodes:
            failures.append(f"{name}: starts no node")

    return {
        "prefixes": prefixes,
        "executables": executables,
        "launch_dir": launch_dir,
        "launch_nodes": nodes,
        "interfaces": [n for n in listed if n],
        "typesupport_libraries": typesupport,
        "observation_fields": sorted(observation.get_fields_and_field_types()),
    }


def main(argv):
    if len(argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    failures = []
    report = check(argv[1], argv[2:], failures)
    if failures:
        print("install tree check failed:\n  " + "\n  ".join(failures), file=sys.stderr)
        print(json.dumps(report, indent=1), file=sys.stderr)
        return 1
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
