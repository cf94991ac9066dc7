"""The learning-parity reference: sb3-contrib's TQC + stable-baselines3's HerReplayBuffer on a
Gymnasium-Robotics Fetch task, with the settings of an egtqc run file spelled out as flags.

It answers "does egtqc learn what the reference learns, with the same settings?" for
`egtqc train --task fetch:push` against `FetchPush-v4`. What is made identical:

- the networks' input: `concat(observation, desired_goal)` like egtqc (sb3's default
  `MultiInputPolicy` would also feed `achieved_goal`, which Fetch's observation already holds);
- TQC: N critics of M quantiles, d dropped per net, hidden sizes, one learning rate for actor,
  critics and temperature, τ, batch, automatic α from 1.0 with target entropy −dim A;
- HER `future` with k sampled goals, a replay of `--buffer` transitions, uniform random actions
  for the first `--learning-starts` steps, one gradient step per environment step after them;
- evaluation: `--eval-episodes` deterministic episodes every `--eval-interval` steps on a
  separate copy of the task; success is `info["is_success"]` at an episode's last step, as
  `egtqc eval` scores it.

Written into `--out`: `evals.csv` (step, success, mean_return, wall_s: one row per
evaluation), `summary.json` when the run is done, and `checkpoint/` (model, replay buffer,
progress) every `--checkpoint-interval` steps, from which a rerun of the same command resumes
(not bit-exactly: the reference only has to be statistically the same run). SIGINT or SIGTERM
stops the run at its next episode end with a checkpoint, as `egtqc train` does, so a run that
takes longer than a machine is kept loses nothing when it is stopped (exit status 130).

Usage (the venv of bench/learning/requirements.txt):

    .cache/venvs/learning/bin/python bench/learning/sb3_her.py --task FetchPush-v4 \\
        --seed 0 --steps 100000 --gamma 0.98 --out runs/parity/sb3/push-a/0
"""

import argparse
import csv
import json
import os
import resource
import signal
import sys
import time

import gymnasium as gym
import numpy as np
import torch as th
from sb3_contrib import TQC
from sb3_contrib.common.wrappers import TimeFeatureWrapper
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

# Gymnasium-Robotics 1.4.2 on MuJoCo 3.17 needs one workaround (the parity reference's).
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools", "parity", "fetch"))
import mujoco317  # noqa: E402,F401  (patches gymnasium-robotics, registers the tasks)


class ObservationAndGoal(BaseFeaturesExtractor):
    """`concat(observation, desired_goal)`: the input egtqc's networks see."""

    def __init__(self, observation_space):
        dim = observation_space["observation"].shape[0] + observation_space["desired_goal"].shape[0]
        super().__init__(observation_space, features_dim=dim)

    def forward(self, obs):
        return th.cat([obs["observation"], obs["desired_goal"]], dim=1)


def make_env(task, time_feature):
    # sb3-contrib's wrapper widens the goal task's "observation" space in place, a space the
    # inner env shares: Gymnasium's passive checker then warns once that the inner env's
    # observations are not within it (harmless; the policy sees the widened ones).
    env = gym.make(task)
    return TimeFeatureWrapper(env) if time_feature else env


def evaluate(model, env, episodes, seed):
    """Deterministic episodes; success at each episode's last step, mean undiscounted return."""
    successes, returns = [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        done, ret, info = False, 0.0, {}
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            ret += float(reward)
            done = terminated or truncated
        successes.append(float(info.get("is_success", 0.0)))
        returns.append(ret)
    return float(np.mean(successes)), float(np.mean(returns))


class Progress(BaseCallback):
    """Evaluations into evals.csv and resumable checkpoints, on the step counts of egtqc's loop."""

    def __init__(self, args, eval_env, start_wall):
        super().__init__()
        self.args, self.eval_env, self.start_wall = args, eval_env, start_wall
        self.signalled = self.stopped = self.episode_ended = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum, _frame):
        print(f"signal {signum}: stopping at the next episode end with a checkpoint", file=sys.stderr, flush=True)
        self.signalled = True

    def _on_step(self):
        step = self.num_timesteps
        a = self.args
        if step % a.eval_interval == 0 or step == a.steps:
            success, ret = evaluate(self.model, self.eval_env, a.eval_episodes, 10_000 + 1_000 * a.seed)
            wall = self.start_wall + time.time() - self.t0
            append_eval(a.out, step, success, ret, wall)
            print(f"step {step:>8}  success {success:.3f}  return {ret:8.2f}  wall {wall:7.0f} s", flush=True)
        if a.checkpoint_interval and step % a.checkpoint_interval == 0 and step < a.steps:
            save_checkpoint(self.model, a.out, step, self.start_wall + time.time() - self.t0)
        # sb3 calls this before it stores the step's transition: on the first step after an
        # episode end the replay holds whole episodes only (HER keeps nothing to truncate), and
        # the resumed run, which starts from a reset, misses this one transition.
        if self.signalled and self.episode_ended and step < a.steps:
            save_checkpoint(self.model, a.out, step, self.start_wall + time.time() - self.t0)
            print(f"stopped at step {step} with a checkpoint", file=sys.stderr, flush=True)
            self.stopped = True
            return False
        self.episode_ended = bool(self.locals["dones"][0])
        return True

    def _on_training_start(self):
        self.t0 = time.time()


def append_eval(out, step, success, ret, wall):
    path = os.path.join(out, "evals.csv")
    new = not os.path.exists(path)
    with open(path, "a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(["step", "success", "mean_return", "wall_s"])
        w.writerow([step, f"{success:.6f}", f"{ret:.6f}", f"{wall:.1f}"])


def save_checkpoint(model, out, step, wall):
    ck = os.path.join(out, "checkpoint")
    tmp = ck + ".tmp"
    os.makedirs(tmp, exist_ok=True)
    model.save(os.path.join(tmp, "model"))
    model.save_replay_buffer(os.path.join(tmp, "replay"))
    with open(os.path.join(tmp, "progress.json"), "w") as f:
        json.dump({"step": step, "wall_s": wall}, f)
    if os.path.exists(ck):
        os.rename(ck, ck + ".old")
    os.rename(tmp, ck)
    if os.path.exists(ck + ".old"):
        import shutil

        shutil.rmtree(ck + ".old")


def drop_evals_after(out, step):
    """A resumed run repeats the steps after its checkpoint: forget their evaluations."""
    path = os.path.join(out, "evals.csv")
    if not os.path.exists(path):
        return
    with open(path) as f:
        rows = list(csv.reader(f))
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(rows[0])
        w.writerows(r for r in rows[1:] if int(r[0]) <= step)


def build(args, env):
    hidden = [int(h) for h in args.hidden.split(",")]
    return TQC(
        "MultiInputPolicy",
        env,
        learning_rate=args.lr,
        buffer_size=args.buffer,
        learning_starts=args.learning_starts,
        batch_size=args.batch,
        tau=args.tau,
        gamma=args.gamma,
        train_freq=1,
        gradient_steps=1,
        ent_coef="auto_1.0",
        target_entropy="auto",
        top_quantiles_to_drop_per_net=args.drop,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(goal_selection_strategy="future", n_sampled_goal=args.her_k),
        policy_kwargs=dict(
            net_arch=hidden,
            n_critics=args.critics,
            n_quantiles=args.atoms,
            features_extractor_class=ObservationAndGoal,
            share_features_extractor=False,
        ),
        seed=args.seed,
        device="cpu",
        verbose=0,
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="FetchPush-v4")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--gamma", type=float, default=0.98)
    ap.add_argument("--hidden", default="256,256", help="hidden sizes of actor and critics")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--tau", type=float, default=0.005)
    ap.add_argument("--critics", type=int, default=2)
    ap.add_argument("--atoms", type=int, default=25)
    ap.add_argument("--drop", type=int, default=2)
    ap.add_argument("--her-k", type=int, default=4)
    ap.add_argument("--buffer", type=int, default=1_000_000)
    ap.add_argument("--learning-starts", type=int, default=1000)
    ap.add_argument("--time-feature", action="store_true")
    ap.add_argument("--eval-interval", type=int, default=5000)
    ap.add_argument("--eval-episodes", type=int, default=50)
    ap.add_argument("--checkpoint-interval", type=int, default=25_000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)

    th.set_num_threads(args.threads)
    os.makedirs(args.out, exist_ok=True)
    if os.path.exists(os.path.join(args.out, "summary.json")):
        print(f"{args.out}: done already", file=sys.stderr)
        return
    env = make_env(args.task, args.time_feature)
    eval_env = make_env(args.task, args.time_feature)
    ck = os.path.join(args.out, "checkpoint")
    done, wall = 0, 0.0
    if os.path.exists(os.path.join(ck, "progress.json")):
        with open(os.path.join(ck, "progress.json")) as f:
            p = json.load(f)
        done, wall = p["step"], p["wall_s"]
        model = TQC.load(os.path.join(ck, "model"), env=env, device="cpu")
        model.load_replay_buffer(os.path.join(ck, "replay"))
        drop_evals_after(args.out, done)
        print(f"resuming at step {done}", file=sys.stderr)
    else:
        model = build(args, env)
        if os.path.exists(os.path.join(args.out, "evals.csv")):
            os.remove(os.path.join(args.out, "evals.csv"))
    with open(os.path.join(args.out, "args.json"), "w") as f:
        json.dump(vars(args), f, indent=1)
    cb = Progress(args, eval_env, wall)
    t0 = time.time()
    model.learn(total_timesteps=args.steps - done, callback=cb, reset_num_timesteps=(done == 0))
    if cb.stopped:
        sys.exit(130)
    with open(os.path.join(args.out, "evals.csv")) as f:
        rows = list(csv.DictReader(f))
    summary = {
        "impl": "sb3-contrib",
        "task": args.task,
        "seed": args.seed,
        "steps": args.steps,
        "final_success": float(rows[-1]["success"]),
        "wall_s": wall + time.time() - t0,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "torch": th.__version__,
    }
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=1)


if __name__ == "__main__":
    main()
