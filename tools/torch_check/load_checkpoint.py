"""Load an egtqc (Rust) checkpoint into PyTorch and run its policy in Gymnasium.

Purpose
-------
This is an interoperability check, independent of the Rust code:

1. The tensors in ``model.safetensors`` really are PyTorch ``nn.Linear`` state
   dicts: the actor and both critic ensembles (``critic`` and
   ``critic_target``) are loaded into plain torch modules with
   ``load_state_dict(..., strict=True)``, so every name and shape is checked
   (a missing, extra or mis-shaped tensor is an error).
2. The Rust Pendulum port behaves like Gymnasium's: the deterministic policy
   ``a = tanh(mu(s))``, scaled onto the action bounds as
   ``low + (a + 1) / 2 * (high - low)`` (what the Rust evaluator does), is run
   in ``gymnasium.make("Pendulum-v1")``. Its mean return should be close to the
   ``final_eval_mean_return`` the Rust run reported on its own Pendulum (the
   start states come from different RNGs, so expect similar, not equal
   values).

It also checks the FNV-1a checksum that ``meta.json`` records for
``model.safetensors`` (so a file caught mid-save is rejected), and reports the
critics' mean atom value Q(s0, a0) at the first state of episode 0 and the
``log_alpha`` / ``gamma`` scalars stored in the file.

Usage
-----
From the repository root, with the torch venv (CPU is enough)::

    .cache/venvs/torch/bin/python tools/torch_check/load_checkpoint.py CKPT_DIR
    .cache/venvs/torch/bin/python tools/torch_check/load_checkpoint.py CKPT_DIR --episodes 20 --json

``CKPT_DIR`` holds ``model.safetensors`` and ``meta.json`` (e.g.
``target/bench/learning/eg-tqc-s0/checkpoint``). Episodes use seeds
0..N-1. ``--json`` prints a single JSON object::

    {"loaded": true, "actor_params": int, "critic_params": int, "episodes": N,
     "mean_return": float, "std_return": float, "gamma": float, "log_alpha": float}

``critic_params`` counts the online critic ensemble (all N members), not the
target copy. ``std_return`` is the population standard deviation (ddof=0).
Exit status is non-zero if anything fails to load.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file
from torch import nn

# Rust task name (meta.json config.train.task) -> Gymnasium environment id.
GYM_IDS = {"pendulum": "Pendulum-v1"}


class Actor(nn.Module):
    """MLP torso (l0, l1, ... with ReLU) and two linear heads, mu and log_std."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: list[int]):
        super().__init__()
        sizes = [obs_dim, *hidden]
        self.n_hidden = len(hidden)
        for i in range(len(hidden)):
            setattr(self, f"l{i}", nn.Linear(sizes[i], sizes[i + 1]))
        self.mu = nn.Linear(sizes[-1], act_dim)
        self.log_std = nn.Linear(sizes[-1], act_dim)

    def torso(self, obs: torch.Tensor) -> torch.Tensor:
        h = obs
        for i in range(self.n_hidden):
            h = torch.relu(getattr(self, f"l{i}")(h))
        return h

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """tanh(mu(s)), in [-1, 1]."""
        return torch.tanh(self.mu(self.torso(obs)))


class QuantileNet(nn.Module):
    """One critic: MLP on concat(obs, action) -> M atoms (l0 .. l{H}, ReLU between)."""

    def __init__(self, in_dim: int, hidden: list[int], atoms: int):
        super().__init__()
        sizes = [in_dim, *hidden, atoms]
        self.n_layers = len(sizes) - 1
        for i in range(self.n_layers):
            setattr(self, f"l{i}", nn.Linear(sizes[i], sizes[i + 1]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i in range(self.n_layers):
            x = getattr(self, f"l{i}")(x)
            if i < self.n_layers - 1:
                x = torch.relu(x)
        return x


class Critic(nn.ModuleList):
    """N quantile critics; state-dict keys are ``{n}.l{i}.{weight,bias}``.

    A ``ModuleList`` itself (not a module holding one), so its keys are exactly the file's
    ``critic.{n}.l{i}.*`` names once the ``critic.`` prefix is stripped.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: list[int], n: int, atoms: int):
        super().__init__(QuantileNet(obs_dim + act_dim, hidden, atoms) for _ in range(n))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Atoms of every critic: (batch, N, M)."""
        x = torch.cat([obs, action], dim=-1)
        return torch.stack([net(x) for net in self], dim=-2)


def strip_prefix(tensors: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    p = prefix + "."
    return {k[len(p):]: v for k, v in tensors.items() if k.startswith(p)}


def fnv1a_hex(data: bytes) -> str:
    """FNV-1a (64-bit) of a byte string, as the Rust checkpoint writer computes it."""
    h = 0xCBF29CE484222325
    prime = 0x100000001B3
    mask = 0xFFFFFFFFFFFFFFFF
    for b in data:
        h = ((h ^ b) * prime) & mask
    return f"{h:016x}"


def n_params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def scalar(tensors: dict[str, torch.Tensor], name: str) -> float:
    t = tensors[name]
    if t.numel() != 1:
        raise ValueError(f"{name}: expected one element, got shape {tuple(t.shape)}")
    return float(t.reshape(()).item())


def run(ckpt: Path, episodes: int, log) -> dict:
    meta = json.loads((ckpt / "meta.json").read_text())
    model_path = ckpt / "model.safetensors"
    raw = model_path.read_bytes()
    expected = meta.get("model_checksum")
    if expected is not None:
        got = fnv1a_hex(raw)
        if got != expected:
            raise ValueError(
                f"{model_path}: FNV-1a {got} != meta.json model_checksum {expected} "
                "(file corrupt, or caught between a save's tensor file and its sidecar)"
            )
        log(f"checksum      model.safetensors FNV-1a {got} matches meta.json")
    tensors = load_file(str(model_path))

    obs_dim, act_dim = int(meta["obs_dim"]), int(meta["act_dim"])
    lc = meta["config"]["learner"]
    actor_hidden = [int(h) for h in lc["actor_hidden"]]
    critic_hidden = [int(h) for h in lc["critic_hidden"]]
    n_critics, atoms = int(lc["critics"]), int(lc["atoms"])
    task = meta["config"]["train"]["task"]

    actor = Actor(obs_dim, act_dim, actor_hidden)
    actor.load_state_dict(strip_prefix(tensors, "actor"), strict=True)
    critic = Critic(obs_dim, act_dim, critic_hidden, n_critics, atoms)
    critic.load_state_dict(strip_prefix(tensors, "critic"), strict=True)
    critic_target = Critic(obs_dim, act_dim, critic_hidden, n_critics, atoms)
    critic_target.load_state_dict(strip_prefix(tensors, "critic_target"), strict=True)
    for m in (actor, critic, critic_target):
        m.eval()

    known = ("actor.", "critic.", "critic_target.", "optim.")
    scalars = ("log_alpha", "gamma", "velocity")
    unknown = sorted(k for k in tensors if not k.startswith(known) and k not in scalars)
    if unknown:
        log(f"note          tensors not checked: {unknown}")
    gamma = scalar(tensors, "gamma")
    log_alpha = scalar(tensors, "log_alpha")
    velocity = scalar(tensors, "velocity")

    log(f"checkpoint    {ckpt}")
    log(f"task          {task} (obs_dim={obs_dim}, act_dim={act_dim})")
    log(f"actor         {obs_dim} -> {actor_hidden} -> mu/log_std {act_dim}: "
        f"{n_params(actor)} params, strict load OK")
    log(f"critic        {n_critics} x ({obs_dim}+{act_dim} -> {critic_hidden} -> {atoms} atoms): "
        f"{n_params(critic)} params, strict load OK (critic_target too)")
    log(f"log_alpha     {log_alpha:.6f} (alpha = {math.exp(log_alpha):.6f})")
    log(f"gamma         {gamma:.6f} (velocity {velocity:.3e})")

    if task not in GYM_IDS:
        raise ValueError(f"task {task!r} has no Gymnasium counterpart here (known: {list(GYM_IDS)})")
    import gymnasium as gym

    env = gym.make(GYM_IDS[task])
    low = np.asarray(env.action_space.low, dtype=np.float64)
    high = np.asarray(env.action_space.high, dtype=np.float64)
    if env.observation_space.shape != (obs_dim,) or env.action_space.shape != (act_dim,):
        raise ValueError(
            f"{GYM_IDS[task]} spaces {env.observation_space.shape}/{env.action_space.shape} "
            f"!= checkpoint dims ({obs_dim},)/({act_dim},)"
        )

    returns = []
    q0 = None
    with torch.no_grad():
        for ep in range(episodes):
            obs, _ = env.reset(seed=ep)
            total, done = 0.0, False
            first = True
            while not done:
                # Same float32 cast as the Rust evaluator.
                o = torch.as_tensor(np.asarray(obs, dtype=np.float32)).unsqueeze(0)
                unit = actor.deterministic(o)
                if ep == 0 and first:
                    z = critic(o, unit)  # (1, N, M)
                    q0 = {
                        "mean": float(z.mean()),
                        "per_critic": [float(v) for v in z.mean(dim=-1)[0]],
                        "target_mean": float(critic_target(o, unit).mean()),
                        "s0": [float(v) for v in o[0]],
                        "a0": [float(v) for v in unit[0]],
                    }
                first = False
                u = unit[0].double().numpy()
                action = low + (u + 1.0) / 2.0 * (high - low)
                obs, reward, terminated, truncated, _ = env.step(action.astype(np.float32))
                total += float(reward)
                done = terminated or truncated
            returns.append(total)
            log(f"episode {ep:3d}   seed {ep:3d}  return {total:10.3f}")
    env.close()

    r = np.asarray(returns, dtype=np.float64)
    mean_ret, std_ret = float(r.mean()), float(r.std())
    if q0 is not None:
        log(f"Q(s0, a0)     {q0['mean']:.3f} mean atom (per critic "
            f"{', '.join(f'{v:.3f}' for v in q0['per_critic'])}; target {q0['target_mean']:.3f}) "
            f"at s0={['%.4f' % v for v in q0['s0']]}, a0={['%.4f' % v for v in q0['a0']]}")
    log(f"return        mean {mean_ret:.3f}  std {std_ret:.3f}  over {episodes} "
        f"{GYM_IDS[task]} episodes (seeds 0..{episodes - 1})")
    return {
        "loaded": True,
        "actor_params": n_params(actor),
        "critic_params": n_params(critic),
        "episodes": episodes,
        "mean_return": mean_ret,
        "std_return": std_ret,
        "gamma": gamma,
        "log_alpha": log_alpha,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("ckpt_dir", type=Path, help="directory with model.safetensors and meta.json")
    ap.add_argument("--episodes", type=int, default=10, help="Gymnasium episodes (seeds 0..N-1)")
    ap.add_argument("--json", action="store_true", help="print one JSON object only")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    torch.set_num_threads(1)
    log = (lambda _msg: None) if args.json else print
    try:
        out = run(args.ckpt_dir, args.episodes, log)
    except Exception as e:  # noqa: BLE001 - report any load failure and exit non-zero
        if args.json:
            print(json.dumps({"loaded": False, "error": f"{type(e).__name__}: {e}"}))
        else:
            print(f"error: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
