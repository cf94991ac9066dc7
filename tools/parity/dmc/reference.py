"""Reference trajectories of dm_control suite tasks for the Rust port's parity test.

Records, for each task in TASKS, with dm_control==1.0.50 and mujoco==3.17.0:

- the action bounds (``action_low`` / ``action_high``, from the action spec), the episode
  step limit (``step_limit``) and sub-steps per control step;
- two episodes (``episodes``): one from dm_control's random reset with ``N_STEPS`` actions,
  one from the upright pose moving forwards with ``N_UPRIGHT`` actions (see ``episode``);
- in each, the physics state at its start (``time``, ``qpos``, ``qvel``; also as the raw
  IEEE-754 bit patterns ``qpos_bits`` / ``qvel_bits`` so that the Rust side restores them
  exactly, since serde_json's default float parsing may be one ulp off for 17-digit numbers),
  the flattened observation there (``reset_obs``), and a fixed, seeded sequence of uniform random actions within the bounds (rounded
  to 4 decimals so that they are exactly representable as short decimals and parse exactly),
  and per step the flattened observation (the task's OrderedDict concatenated in its key
  order, as ``control.flatten_observation`` does), the reward and whether the step ended the
  episode (``last``);
- ``episode_length``: the number of steps of a full episode with the same actions repeated
  cyclically (1000 for all these tasks), to check the time limit.

Floats are written with ``repr`` (Python's ``json`` does that): nothing is rounded.

``tasks/tests/dmc_parity.rs`` runs this script (in ``.cache/venvs/parity``, which
``cargo xtask provision`` creates from ``tools/parity/requirements.txt``) before comparing. By
hand, from the repository root:

    MUJOCO_GL=disable .cache/venvs/parity/bin/python tools/parity/dmc/reference.py --out DIR

writes ``DIR/<task>.json`` for every task (task names as arguments record only those).
"""

import argparse
import json
import os
import struct

import numpy as np
from dm_control import suite

TASKS = [
    "hopper-stand", "hopper-hop", "walker-stand", "walker-walk", "walker-run",
    "humanoid-stand", "humanoid-walk", "humanoid-run",
]
N_STEPS = 250
N_UPRIGHT = 100
# The forward velocity component of the upright episodes' initial state, per domain.
FORWARD_DOF = {"hopper": ("rootx", None), "walker": ("rootx", None), "humanoid": ("root", 0)}
SEED = 7


def bits(a):
  return [struct.unpack("<Q", struct.pack("<d", float(x)))[0] for x in a]


def flat(obs):
  return [float(x) for v in obs.values() for x in np.asarray(v, dtype=np.float64).ravel()]


def floats(a):
  return [float(x) for x in np.asarray(a, dtype=np.float64).ravel()]


def episode(env, domain, kind, actions):
  """Records one episode segment: from the random reset (`kind == "reset"`) or from the
  model's upright pose `qpos0` moving forwards (`kind == "upright"`: the root x velocity set
  to 1.5 — `rootx` for hopper and walker, the free joint `root`'s x for the humanoid — so
  that the stand, hop and move reward terms are exercised away from 0)."""
  ts = env.reset()
  physics = env.physics
  if kind == "upright":
    joint, index = FORWARD_DOF[domain]
    with physics.reset_context():
      if index is None:
        physics.named.data.qvel[joint] = 1.5
      else:
        physics.named.data.qvel[joint][index] = 1.5
    ts = ts._replace(observation=env.task.get_observation(physics))
  assert not np.any(physics.data.qacc_warmstart), "warm start is not zero after reset"
  qpos = physics.data.qpos.copy()
  qvel = physics.data.qvel.copy()
  time0 = float(physics.data.time)
  steps = []
  for a in actions:
    t = env.step(a)
    steps.append({"obs": flat(t.observation), "reward": float(t.reward), "last": bool(t.last())})
  return {
      "start": kind,
      "time": time0,
      "qpos": floats(qpos),
      "qvel": floats(qvel),
      "qpos_bits": bits(qpos),
      "qvel_bits": bits(qvel),
      "reset_obs": flat(ts.observation),
      "actions": [floats(a) for a in actions],
      "steps": steps,
  }


def record(task):
  domain, name = task.split("-")
  env = suite.load(domain, name, task_kwargs={"random": SEED})
  spec = env.action_spec()
  rng = np.random.RandomState(SEED + 1000)
  n_steps, n_upright = N_STEPS, N_UPRIGHT
  shape = (n_steps, spec.shape[0])
  actions = np.round(rng.uniform(spec.minimum, spec.maximum, size=shape), 4)
  small = np.round(0.3 * rng.uniform(spec.minimum, spec.maximum, size=(n_upright, shape[1])), 4)
  episodes = [episode(env, domain, "reset", actions), episode(env, domain, "upright", small)]
  # Full episode length with the same actions repeated.
  env.reset()
  length = 0
  while True:
    t = env.step(actions[length % n_steps])
    length += 1
    if t.last():
      break
  return {
      "task": task,
      "dm_control": "1.0.50",
      "seed": SEED,
      "n_sub_steps": int(env._n_sub_steps),
      "step_limit": float(env._step_limit),
      "episode_length": length,
      "action_low": floats(spec.minimum),
      "action_high": floats(spec.maximum),
      "episodes": episodes,
  }


def main():
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("--out", required=True, help="directory for the <task>.json files")
  parser.add_argument("tasks", nargs="*", help="default: all of " + ", ".join(TASKS))
  args = parser.parse_args()
  unknown = [t for t in args.tasks if t not in TASKS]
  if unknown:
    parser.error(f"unknown task(s) {unknown}; known: {TASKS}")
  os.makedirs(args.out, exist_ok=True)
  for task in args.tasks or TASKS:
    data = record(task)
    path = os.path.join(args.out, task + ".json")
    with open(path, "w") as f:
      json.dump(data, f, separators=(",", ":"))
    rewards = [s['reward'] for e in data['episodes'] for s in e['steps']]
    print(f"{task}: {os.path.getsize(path)} bytes, episode_length {data['episode_length']}, "
          f"reward range [{min(rewards)}, {max(rewards)}], {sum(r > 0 for r in rewards)} > 0, "
          f"step_limit {data['step_limit']!r}, n_sub_steps {data['n_sub_steps']}")


if __name__ == "__main__":
  main()
