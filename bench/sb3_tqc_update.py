"""Training throughput of sb3-contrib's TQC.train() on CPU, Hopper-like shapes.

Measures gradient updates per second of the real `sb3_contrib.TQC.train`
(batch 256, net_arch [256, 256] for actor and critics, 25 quantiles per critic,
2 top quantiles dropped per net, automatic entropy coefficient) for a given
number of critics and torch threads. The environment is a tiny gymnasium.Env
with Hopper's spaces (obs Box(-inf, inf, (11,)), action Box(-1, 1, (3,))); it
only exists to give the model its spaces: the replay buffer is filled directly
with 10_000 random transitions, and no environment step is timed.

Usage (from the repository root, with the bench venv):

    .cache/venvs/torch/bin/python bench/sb3_tqc_update.py --critics 2 --threads 2
    .cache/venvs/torch/bin/python bench/sb3_tqc_update.py --critics 5 --json

With --json exactly one JSON object is printed on stdout:
{"impl": "sb3-contrib", "critics": N, "threads": T, "batch": 256, "updates": K,
 "updates_per_s": ..., "peak_rss_mb": ..., "torch": ..., "sb3_contrib": ...}
"""

import argparse
import json
import resource
import sys
import tempfile
import time

import gymnasium as gym
import numpy as np

OBS_DIM = 11
ACT_DIM = 3
BATCH = 256
BUFFER_SIZE = 100_000
N_TRANSITIONS = 10_000


class HopperShapedEnv(gym.Env):
    """Spaces of Hopper-v4/v5, dynamics of nothing (random observations)."""

    metadata = {"render_modes": []}

    def __init__(self):
        super().__init__()
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float32)
        self._t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self.np_random.standard_normal(OBS_DIM).astype(np.float32), {}

    def step(self, action):
        self._t += 1
        obs = self.np_random.standard_normal(OBS_DIM).astype(np.float32)
        return obs, float(self.np_random.standard_normal()), False, self._t >= 1000, {}


def fill_replay_buffer(rb):
    """Fills an SB3 replay buffer (n_envs = 1) with N_TRANSITIONS random transitions, seed 0."""
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((N_TRANSITIONS, 1, OBS_DIM)).astype(np.float32)
    next_obs = rng.standard_normal((N_TRANSITIONS, 1, OBS_DIM)).astype(np.float32)
    act = rng.uniform(-1.0, 1.0, (N_TRANSITIONS, 1, ACT_DIM)).astype(np.float32)
    rew = rng.standard_normal((N_TRANSITIONS, 1)).astype(np.float32)
    done = (rng.random((N_TRANSITIONS, 1)) < 0.01).astype(np.float32)
    for i in range(N_TRANSITIONS):
        rb.add(obs[i], next_obs[i], act[i], rew[i], done[i], [{}])
    assert rb.size() == N_TRANSITIONS, rb.size()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--critics", type=int, default=2, help="number of critics N (default 2)")
    ap.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")
    ap.add_argument("--updates", type=int, default=300, help="timed gradient steps K (default 300)")
    ap.add_argument("--warmup", type=int, default=30, help="untimed warm-up gradient steps (default 30)")
    ap.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(1)

    import sb3_contrib
    from sb3_contrib import TQC
    from stable_baselines3.common.logger import configure

    env = HopperShapedEnv()
    model = TQC(
        "MlpPolicy",
        env,
        batch_size=BATCH,
        buffer_size=BUFFER_SIZE,
        learning_starts=0,
        top_quantiles_to_drop_per_net=2,
        policy_kwargs=dict(n_critics=args.critics, n_quantiles=25, net_arch=[256, 256]),
        device="cpu",
        seed=0,
        verbose=0,
    )
    logdir = tempfile.TemporaryDirectory(prefix="sb3_tqc_bench_")
    model.set_logger(configure(logdir.name, []))

    fill_replay_buffer(model.replay_buffer)

    if args.warmup > 0:
        model.train(gradient_steps=args.warmup, batch_size=BATCH)
    t0 = time.perf_counter()
    model.train(gradient_steps=args.updates, batch_size=BATCH)
    elapsed = time.perf_counter() - t0
    assert model._n_updates == args.warmup + args.updates

    peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    result = {
        "impl": "sb3-contrib",
        "critics": args.critics,
        "threads": args.threads,
        "batch": BATCH,
        "updates": args.updates,
        "updates_per_s": args.updates / elapsed,
        "peak_rss_mb": round(peak_rss_mb, 1),
        "torch": torch.__version__,
        "sb3_contrib": sb3_contrib.__version__,
    }
    logdir.cleanup()
    if args.json:
        # allow_nan=False: a NaN or infinity must fail here, not print a token that is not
        # JSON (`cargo xtask bench` reads this with serde_json).
        print(json.dumps(result, allow_nan=False))
    else:
        print(f"sb3-contrib {result['sb3_contrib']} (torch {result['torch']}): TQC.train, "
              f"critics={args.critics} threads={args.threads} batch={BATCH}: "
              f"{args.updates} updates in {elapsed:.2f} s = {result['updates_per_s']:.1f} updates/s, "
              f"peak RSS {peak_rss_mb:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
