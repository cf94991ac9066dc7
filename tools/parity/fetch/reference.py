"""Reference trajectories of the Gymnasium-Robotics 1.4.2 Fetch v4 tasks (MuJoCo 3.17.0).

Writes `<out>/<task>.json`; `tasks/tests/fetch_parity.rs` runs it and replays what it
records. Per task: the constants that `_env_setup` extracts
(initial qpos/qvel/time, initial_gripper_xpos, height_offset) and two episodes on the same env
(seeded uniform random actions; a seeded noisy scripted reach/grasp/move controller that
touches, grasps, pushes or slides the object). Per episode: the simulator state right after
`reset(seed=...)` (qpos, qvel, mocap_pos, mocap_quat, goal, time), the 50 actions in [-1, 1]^4,
and per step observation, achieved_goal, desired_goal, reward, terminated, truncated,
is_success. Floats are written with Python's repr (round-trip exact).

By hand, in the venv `cargo xtask provision` creates from `tools/parity/requirements.txt`:
    .cache/venvs/parity/bin/python tools/parity/fetch/reference.py --out DIR [TASK ...]

The MuJoCo 3.17 workaround Gymnasium-Robotics 1.4.2 needs is in `mujoco317.py` beside this
file (imported first).
"""

import argparse
import json
import os

import numpy as np

import mujoco317  # noqa: F401  (patches gymnasium-robotics, registers the tasks)
import gymnasium as gym
import gymnasium_robotics
import mujoco

TASKS = {
    "reach": ("FetchReach-v4", 11),
    "push": ("FetchPush-v4", 12),
    "pick-and-place": ("FetchPickAndPlace-v4", 13),
    "slide": ("FetchSlide-v4", 14),
}
STEPS = 50


def floats(a):
    return [float(x) for x in np.asarray(a, dtype=np.float64).ravel()]


def scripted_action(obs, rng, t):
    """A noisy pick-and-move controller, so that episodes touch, grasp and push the object."""
    o = obs["observation"]
    grip = o[:3]
    if o.shape[0] == 10:  # reach: head for the goal
        target, grasp = obs["desired_goal"], 1.0
    else:
        obj = o[3:6]
        if t < 15:
            target, grasp = obj + np.array([0.0, 0.0, 0.05]), 1.0
        elif t < 25:
            target, grasp = obj, 1.0
        elif t < 32:
            target, grasp = obj, -1.0
        else:
            target, grasp = obs["desired_goal"], -1.0
    a = np.empty(4)
    a[:3] = 10.0 * (target - grip)
    a[3] = grasp
    a += rng.uniform(-0.2, 0.2, size=4)
    return np.clip(a, -1.0, 1.0)


def episode(env, seed, kind):
    u = env.unwrapped
    obs, _ = env.reset(seed=seed)
    d = u.data
    out = {
        "kind": kind,
        "seed": seed,
        "reset": {
            "qpos": floats(d.qpos),
            "qvel": floats(d.qvel),
            "mocap_pos": floats(d.mocap_pos),
            "mocap_quat": floats(d.mocap_quat),
            "goal": floats(u.goal),
            "time": float(d.time),
            "observation": floats(obs["observation"]),
            "achieved_goal": floats(obs["achieved_goal"]),
            "desired_goal": floats(obs["desired_goal"]),
        },
    }
    rng = np.random.default_rng(1000 + seed)
    steps = []
    for t in range(STEPS):
        if kind == "random":
            a = rng.uniform(-1.0, 1.0, size=4)
        else:
            a = scripted_action(obs, rng, t)
        obs, reward, terminated, truncated, info = env.step(a)
        steps.append(
            {
                "action": floats(a),
                "observation": floats(obs["observation"]),
                "achieved_goal": floats(obs["achieved_goal"]),
                "desired_goal": floats(obs["desired_goal"]),
                "reward": float(reward),
                "terminated": bool(terminated),
                "truncated": bool(truncated),
                "is_success": float(info["is_success"]),
            }
        )
    out["steps"] = steps
    out["horizon"] = horizon(env, seed, out)
    return out


def horizon(env, seed, ep, trials=4):
    """The first step at which the episode is ill-conditioned, or None.

    Replays the episode's actions from its reset state with every qpos and qvel component
    moved by one ulp (seeded random directions), `trials` times. The MuJoCo of the `mujoco`
    wheel and the libmujoco that Rust links are different builds of 3.17.0 and differ at that
    level (~1e-16), so where Python itself moves by more than the parity tolerance (1e-8) under
    such a perturbation, a port matching Python to 1e-8 there is luck, not evidence. (FetchSlide
    gives 0 for every episode: the puck-on-table contact moves by ~1e-6 per ulp of the puck's
    state. Its random episode still matches, because the Rust and Python puck states stay
    bitwise equal while the gripper does not touch the puck.)
    """
    u = env.unwrapped
    rng = np.random.default_rng(7 + seed)
    first = None
    for _ in range(trials):
        env.reset(seed=seed)
        for arr in (u.data.qpos, u.data.qvel):
            toward = np.where(rng.uniform(size=arr.shape) < 0.5, -np.inf, np.inf)
            arr[:] = np.nextafter(arr, toward)
        mujoco.mj_forward(u.model, u.data)
        for t, s in enumerate(ep["steps"]):
            obs, *_ = env.step(np.array(s["action"]))
            err = max(
                np.abs(obs["observation"] - np.array(s["observation"])).max(),
                np.abs(obs["achieved_goal"] - np.array(s["achieved_goal"])).max(),
            )
            if err > 1e-8:
                first = t if first is None else min(first, t)
                break
    return first


def record(task, env_id, seed):
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == STEPS, env.spec.max_episode_steps
    u = env.unwrapped
    out = {
        "task": task,
        "env_id": env_id,
        "versions": {
            "mujoco": mujoco.__version__,
            "gymnasium_robotics": gymnasium_robotics.__version__,
            "gymnasium": gym.__version__,
            "numpy": np.__version__,
        },
        "dt": float(u.dt),
        "setup": {
            "initial_qpos": floats(u.initial_qpos),
            "initial_qvel": floats(u.initial_qvel),
            "initial_time": float(u.initial_time),
            "initial_gripper_xpos": floats(u.initial_gripper_xpos),
            "height_offset": float(u.height_offset) if u.has_object else None,
        },
        # A second reset on the same env: Python's state carries nothing over.
        "episodes": [episode(env, seed, "random"), episode(env, seed + 100, "scripted")],
    }
    env.close()
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="directory for the <task>.json files")
    parser.add_argument("tasks", nargs="*", help="default: all of " + ", ".join(list(TASKS)))
    args = parser.parse_args()
    unknown = [t for t in args.tasks if t not in list(TASKS)]
    if unknown:
        parser.error(f"unknown task(s) {unknown}; known: {list(TASKS)}")
    os.makedirs(args.out, exist_ok=True)
    for task in args.tasks or list(TASKS):
        env_id, seed = TASKS[task]
        data = record(task, env_id, seed)
        path = os.path.join(args.out, f"{task}.json")
        with open(path, "w") as f:
            json.dump(data, f)
            f.write("\n")
        print(f"{path}: {os.path.getsize(path)} bytes")


if __name__ == "__main__":
    main()
