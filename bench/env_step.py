"""Environment-step throughput of the Python reference simulators (the Python side of
`egtqc bench env` / `cargo xtask bench env`).

`dmc:<domain>-<task>` runs dm_control's `suite.load(domain, task)`; `fetch:<task>` runs
Gymnasium-Robotics' `gymnasium.make("Fetch<Task>-v4")` (with the mujoco 3.17 workaround of
`tools/parity/fetch/reference.py`). Actions are seeded uniformly random inside the action
bounds; the episode is reset on `time_step.last()` (dm_control) or on terminated/truncated
(Gymnasium). Only reset and step are timed (`time.perf_counter`), not drawing actions.

    MUJOCO_GL=disable .cache/venvs/parity/bin/python bench/env_step.py --task dmc:hopper-hop --json
    .cache/venvs/parity/bin/python bench/env_step.py --task fetch:reach --json

`--json` prints exactly one JSON object on stdout:
    {"impl": "dm_control"|"gymnasium-robotics", "task": ..., "steps": ..., "steps_per_s": ...}
`steps_per_s` is null if the timer measured no time: JSON has no Infinity, and `cargo xtask
bench` reads this with serde_json (null shows as n/a).
"""

import argparse
import importlib.util
import json
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FETCH_IDS = {
    "reach": "FetchReach-v4",
    "push": "FetchPush-v4",
    "slide": "FetchSlide-v4",
    "pick-and-place": "FetchPickAndPlace-v4",
}


def bench_dmc(name, steps, seed):
    os.environ.setdefault("MUJOCO_GL", "disable")
    from dm_control import suite

    domain, _, task = name.partition("-")
    if not task:
        raise SystemExit(f"dmc task {name!r} is not of the form <domain>-<task>")
    env = suite.load(domain, task, task_kwargs={"random": seed})
    spec = env.action_spec()
    low = np.broadcast_to(spec.minimum, spec.shape).astype(np.float64)
    high = np.broadcast_to(spec.maximum, spec.shape).astype(np.float64)
    rng = np.random.default_rng(seed)
    resets = 1
    t = time.perf_counter()
    env.reset()
    timed = time.perf_counter() - t
    for _ in range(steps):
        a = rng.uniform(low, high)
        t = time.perf_counter()
        ts = env.step(a)
        if ts.last():
            env.reset()
            resets += 1
        timed += time.perf_counter() - t
    return "dm_control", timed, resets


def load_fetch_reference():
    """Imports tools/parity/fetch/reference.py, which patches gymnasium_robotics for mujoco
    3.17 and registers the Fetch envs on import."""
    path = os.path.join(ROOT, "tools", "parity", "fetch", "reference.py")
    spec = importlib.util.spec_from_file_location("fetch_reference", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def bench_fetch(name, steps, seed):
    if name not in FETCH_IDS:
        raise SystemExit(f"unknown Fetch task {name!r}; known: {', '.join(FETCH_IDS)}")
    load_fetch_reference()
    import gymnasium as gym

    env = gym.make(FETCH_IDS[name])
    low = env.action_space.low.astype(np.float64)
    high = env.action_space.high.astype(np.float64)
    rng = np.random.default_rng(seed)
    resets = 1
    t = time.perf_counter()
    env.reset(seed=seed)
    timed = time.perf_counter() - t
    for _ in range(steps):
        a = rng.uniform(low, high)
        t = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
            resets += 1
        timed += time.perf_counter() - t
    env.close()
    return "gymnasium-robotics", timed, resets


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", required=True, help="dmc:<domain>-<task> or fetch:<task>")
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    if args.steps <= 0:
        raise SystemExit("--steps must be positive")
    if args.task.startswith("dmc:"):
        impl, timed, resets = bench_dmc(args.task[4:], args.steps, args.seed)
    elif args.task.startswith("fetch:"):
        impl, timed, resets = bench_fetch(args.task[6:], args.steps, args.seed)
    else:
        raise SystemExit(f"unsupported task {args.task!r} (expected dmc:* or fetch:*)")
    out = {
        "impl": impl,
        "task": args.task,
        "steps": args.steps,
        "steps_per_s": args.steps / timed if timed > 0 else None,
        "resets": resets,
    }
    if args.json:
        # allow_nan=False: a NaN or infinity must fail here, not print a token that is not JSON.
        print(json.dumps(out, allow_nan=False))
    else:
        rate = "n/a" if out["steps_per_s"] is None else f"{out['steps_per_s']:.0f}"
        print(f"{impl} {args.task}: {rate} env steps/s over {args.steps} steps ({resets} resets)")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
