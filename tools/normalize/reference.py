"""Reference statistics of observation normalization, from stable-baselines3 itself.

Feeds one seeded stream of steps to sb3's `RunningMeanStd` exactly as egtqc's
`ObsNormalizer::observe` does (per step: the observation as one row; the achieved and the
desired goal as one batch of two rows into a shared goal statistic), and after every step
normalizes a probe input the way `VecNormalize.normalize_obs` does
(`clip((x - mean) / sqrt(var + epsilon), -clip, clip)` in float64, then float32). A second
part runs a real `VecNormalize` over a Box-observation VecEnv of two copies replaying the
same observations, so the statistic is also checked where sb3 updates it itself (one
update per vector step of two rows).

Rows are float32 values handed to sb3 as float64 arrays (egtqc widens each value before
summing; numpy would sum float32 batches in float32).

Writes `egtqc_core/tests/fixtures/normalize_reference.json`; `egtqc_core/tests/normalize_sb3.rs`
replays it. Regenerate with the venv of bench/learning/requirements.txt:

    .cache/venvs/learning/bin/python tools/normalize/reference.py
"""

import json
import os

import gymnasium as gym
import numpy as np
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

OBS_DIM, GOAL_DIM, STEPS = 5, 3, 60
CLIP, EPSILON = 5.0, 1e-8
OUT = os.path.join(os.path.dirname(__file__), "..", "..", "egtqc_core", "tests", "fixtures",
                   "normalize_reference.json")


def f32(a):
    return np.asarray(a, dtype=np.float32)


def normalize(x, rms):
    return f32(np.clip((x.astype(np.float64) - rms.mean) / np.sqrt(rms.var + EPSILON), -CLIP, CLIP))


def observer_stream(rng):
    scales = np.array([1.0, 1e-3, 50.0, 0.1, 3.0])
    obs = f32(rng.standard_normal((STEPS, OBS_DIM)) * scales + np.arange(OBS_DIM))
    achieved = f32(rng.uniform(1.0, 1.5, (STEPS, GOAL_DIM)))
    desired = f32(rng.uniform(1.0, 1.5, (STEPS, GOAL_DIM)))
    probe = f32(np.concatenate([rng.standard_normal(OBS_DIM) * scales * 4, rng.uniform(0.5, 2.0, GOAL_DIM)]))
    obs_rms, goal_rms = RunningMeanStd(shape=(OBS_DIM,)), RunningMeanStd(shape=(GOAL_DIM,))
    steps = []
    for t in range(STEPS):
        obs_rms.update(obs[t : t + 1].astype(np.float64))
        goal_rms.update(np.stack([achieved[t], desired[t]]).astype(np.float64))
        normalized = np.concatenate([normalize(probe[:OBS_DIM], obs_rms), normalize(probe[OBS_DIM:], goal_rms)])
        steps.append({
            "obs_mean": obs_rms.mean.tolist(), "obs_var": obs_rms.var.tolist(), "obs_count": obs_rms.count,
            "goal_mean": goal_rms.mean.tolist(), "goal_var": goal_rms.var.tolist(),
            "goal_count": goal_rms.count, "normalized_probe": [float(x) for x in normalized],
        })
    return {
        "obs": obs.tolist(), "achieved": achieved.tolist(), "desired": desired.tolist(),
        "probe": probe.tolist(), "steps": steps,
    }


class Replay(gym.Env):
    """Plays back fixed observations, so VecNormalize sees a known stream."""

    def __init__(self, rows):
        self.rows, self.t = rows, 0
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return self.rows[0], {}

    def step(self, action):
        self.t += 1
        return self.rows[self.t], 0.0, False, False, {}


def vecnormalize_stream(rng):
    rows = rng.standard_normal((2, 21, OBS_DIM)) * np.array([2.0, 0.01, 7.0, 1.0, 0.5])
    rows = f32(rows).astype(np.float64)
    venv = DummyVecEnv([lambda r=rows[0]: Replay(r), lambda r=rows[1]: Replay(r)])
    vn = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=CLIP, epsilon=EPSILON)
    normalized = [vn.reset().tolist()]
    for _ in range(20):
        obs, _, _, _ = vn.step(np.zeros((2, 1), np.float32))
        normalized.append(obs.tolist())
    return {
        "rows": rows.tolist(), "normalized": normalized,
        "mean": vn.obs_rms.mean.tolist(), "var": vn.obs_rms.var.tolist(), "count": vn.obs_rms.count,
    }


def main():
    rng = np.random.default_rng(20261224)
    out = {"clip": CLIP, "epsilon": EPSILON, "obs_dim": OBS_DIM, "goal_dim": GOAL_DIM,
           "observer": observer_stream(rng), "vecnormalize": vecnormalize_stream(rng)}
    with open(OUT, "w") as f:
        json.dump(out, f)
    print(f"wrote {os.path.normpath(OUT)}")


if __name__ == "__main__":
    main()
