"""Golden fixture for the EG-TQC learner: three consecutive update steps.

An independent PyTorch (autograd, float64) reference of three consecutive
EG-TQC update steps (TQC with an entropy-guided discount factor), written from
the project's spec, not from sb3-contrib. It writes

    egtqc_core/tests/fixtures/tqc_golden.safetensors   all tensors
    egtqc_core/tests/fixtures/tqc_golden.json          config + scalar outputs

Regenerate (from the repository root, needs the torch venv, which `cargo test`
never uses):

    python3 -m venv .cache/venvs/torch
    .cache/venvs/torch/bin/pip install -r bench/requirements.txt
    .cache/venvs/torch/bin/python tools/golden/tqc_golden.py

The output is deterministic (fixed seeds; CPU, float64).

Sizes: obs_dim=5, act_dim=2, hidden=[16,16] (actor and critics), N=3 critics,
M=7 atoms, d=2 atoms dropped per net (K = N*(M-d) = 15 kept target atoms),
B=8, T=3 steps.

Inputs (stored F32; every value is exactly a float32, the computation runs in
float64 on those values):
  actor.{l0,l1,mu,log_std}.{weight,bias}      nn.Linear layout: weight (out,in), y = x W^T + b
  critic.{n}.l{i}.{weight,bias}               n=0..N-1, i=0,1,2 (l2 outputs M atoms)
  critic_target.{n}.l{i}.{weight,bias}        critic + 0.01*randn (so they differ)
  log_alpha, gamma, velocity                  shape [1]; the float32 roundings of
                                              -0.3, 0.985, 2e-3 (the JSON holds both)
  batch.{t}.{obs,action,reward,next_obs,terminated}, noise.{t}.{pi,next}
Hyper-parameters (JSON "config") are used as the float64 values of their
decimals (lr=3e-4, tau=0.005, omega=0.9, eta=1e-3, ...).

Policy sample at s with noise eps: h = MLP(s); mu, ls_raw = heads(h);
ls = clamp(ls_raw, -20, 2); std = exp(ls); u = mu + std*eps; a = tanh(u);
log_prob = sum_i [-0.5*((u-mu)/std)^2 - ls - 0.5 log(2 pi) - log(1 - tanh(u)^2)],
log(1 - tanh(u)^2) = 2*(log 2 - u - softplus(-2u)) exactly (no epsilon).
actor.log_std.bias[0] is raised by 2.5 after init so some log_std entries clamp.

One update step t (this exact order):
  1. a_pi, logp_pi = sample(actor, obs, noise.pi)       (kept in the graph)
  2. alpha = exp(log_alpha) (value before this step's update, constant);
     J_alpha = mean(log_alpha * (-logp_pi.detach() - target_entropy)); Adam on log_alpha
  3. v <- omega*v + eta*J_alpha ; gamma <- clip(gamma + v, gamma_min, gamma_max)
  4. no grad: a', logp' = sample(actor, next_obs, noise.next);
     Z = critic_target(next_obs, a') as (B, N*M) critic-major, sorted ascending,
     smallest K kept; y = r + (1-term)*gamma*(Zkept - alpha*logp')       (B,K)
  5. z = critic(obs, action) (B,N,M); delta[b,n,m,j] = y[b,j] - z[b,n,m];
     huber(kappa=1); tau_m = (2m+1)/(2M); w = |tau_m - 1{delta<0}| (detached);
     critic_loss = mean over all B*N*M*K of w*huber; Adam on critic params
  6. with the UPDATED critics: q = critic(obs, a_pi).mean over (N,M);
     actor_loss = mean(alpha*logp_pi - q); Adam on actor params only
  7. Polyak: target <- (1-tau)*target + tau*critic
  entropy = mean(-logp_pi) (detached) recorded per step.
Adam: torch.optim.Adam, betas (0.9, 0.999), eps 1e-8, no weight decay; three
separate optimizers (actor, critics, log_alpha).

Outputs (F64): out.{t}.{alpha_loss,critic_loss,actor_loss,entropy,log_alpha,
gamma,velocity} ([1]; log_alpha after the step, gamma/velocity after 3.),
out.{t}.{log_prob,next_log_prob} (B,), out.{t}.action_pi (B,2),
out.{t}.target (B,K), out.{t}.current (B,N,M);
grad.0.log_alpha, grad.0.critic.* (critic-loss grads), grad.0.actor.*
(actor-loss grads), all before the step-0 Adam steps;
final.actor.*, final.critic.*, final.critic_target.*, final.log_alpha,
final.gamma, final.velocity, final.adam.critic.0.l1.weight.{m,v}
(exp_avg, exp_avg_sq of the critic optimizer after the last step).

Before writing, the script checks the step-0 autograd gradients against
central finite differences (float64, 4-point stencil) on random entries of
every parameter tensor and asserts agreement (rel err < 1e-6).
"""

import json
import math
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import save_file

# ----------------------------------------------------------------------------- config
OBS_DIM = 5
ACT_DIM = 2
HIDDEN = [16, 16]
N_CRITICS = 3
N_ATOMS = 7
DROP = 2
K_KEEP = N_CRITICS * (N_ATOMS - DROP)
BATCH = 8
STEPS = 3

CONFIG = {
    "obs_dim": OBS_DIM,
    "act_dim": ACT_DIM,
    "hidden": HIDDEN,
    "n_critics": N_CRITICS,
    "n_atoms": N_ATOMS,
    "top_atoms_dropped_per_net": DROP,
    "n_target_atoms_kept": K_KEEP,
    "batch_size": BATCH,
    "steps": STEPS,
    "lr_actor": 3e-4,
    "lr_critic": 3e-4,
    "lr_alpha": 3e-4,
    "adam_betas": [0.9, 0.999],
    "adam_eps": 1e-8,
    "weight_decay": 0.0,
    "tau": 0.005,
    "target_entropy": -float(ACT_DIM),
    "omega": 0.9,
    "eta": 1e-3,
    "gamma_min": 0.95,
    "gamma_max": 0.99,
    "huber_kappa": 1.0,
    "log_std_min": -20.0,
    "log_std_max": 2.0,
    "log_std_bias0_offset": 2.5,
    "target_perturb_std": 0.01,
}
NOMINAL_SCALARS = {"log_alpha": -0.3, "gamma": 0.985, "velocity": 2e-3}

SEED = 20240611
ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
FIXTURE_DIR = os.path.join(ROOT, "egtqc_core", "tests", "fixtures")

ACTOR_LAYERS = ["l0", "l1", "mu", "log_std"]
LOG_2PI = math.log(2.0 * math.pi)
LOG_2 = math.log(2.0)


def f32_exact(x: float) -> float:
    """The float64 value of the float32 rounding of x."""
    return float(np.float32(x))


# ----------------------------------------------------------------------------- inputs
def make_linear_f32(n_in: int, n_out: int):
    """torch default nn.Linear init (float32), from the global seeded generator."""
    lin = torch.nn.Linear(n_in, n_out, dtype=torch.float32)
    return lin.weight.detach().clone(), lin.bias.detach().clone()


def make_inputs():
    torch.manual_seed(SEED)
    inputs = {}
    # actor
    dims = [OBS_DIM] + HIDDEN
    for i in range(len(HIDDEN)):
        w, b = make_linear_f32(dims[i], dims[i + 1])
        inputs[f"actor.l{i}.weight"], inputs[f"actor.l{i}.bias"] = w, b
    for head in ["mu", "log_std"]:
        w, b = make_linear_f32(HIDDEN[-1], ACT_DIM)
        inputs[f"actor.{head}.weight"], inputs[f"actor.{head}.bias"] = w, b
    b = inputs["actor.log_std.bias"].clone()
    b[0] += np.float32(CONFIG["log_std_bias0_offset"])  # float32 addition
    inputs["actor.log_std.bias"] = b
    # critics
    cdims = [OBS_DIM + ACT_DIM] + HIDDEN + [N_ATOMS]
    for n in range(N_CRITICS):
        for i in range(len(cdims) - 1):
            w, b = make_linear_f32(cdims[i], cdims[i + 1])
            inputs[f"critic.{n}.l{i}.weight"], inputs[f"critic.{n}.l{i}.bias"] = w, b
    # target critics: copy + 0.01*randn, all in float32
    for n in range(N_CRITICS):
        for i in range(len(cdims) - 1):
            for kind in ["weight", "bias"]:
                src = inputs[f"critic.{n}.l{i}.{kind}"]
                noise = torch.randn(src.shape, dtype=torch.float32)
                inputs[f"critic_target.{n}.l{i}.{kind}"] = src + np.float32(
                    CONFIG["target_perturb_std"]) * noise
    # scalars (shape [1], float32)
    for k, v in NOMINAL_SCALARS.items():
        inputs[k] = torch.tensor([v], dtype=torch.float32)
    # batches and noise
    for t in range(STEPS):
        inputs[f"batch.{t}.obs"] = torch.randn(BATCH, OBS_DIM, dtype=torch.float32)
        inputs[f"batch.{t}.action"] = (
            torch.rand(BATCH, ACT_DIM, dtype=torch.float32) * np.float32(1.98) - np.float32(0.99))
        inputs[f"batch.{t}.reward"] = torch.randn(BATCH, dtype=torch.float32)
        inputs[f"batch.{t}.next_obs"] = torch.randn(BATCH, OBS_DIM, dtype=torch.float32)
        n_term = 2 + (t % 2)  # 2 or 3 terminal transitions
        term = torch.zeros(BATCH, dtype=torch.float32)
        term[torch.randperm(BATCH)[:n_term]] = 1.0
        inputs[f"batch.{t}.terminated"] = term
        inputs[f"noise.{t}.pi"] = torch.randn(BATCH, ACT_DIM, dtype=torch.float32)
        inputs[f"noise.{t}.next"] = torch.randn(BATCH, ACT_DIM, dtype=torch.float32)
    for k, v in inputs.items():
        assert v.dtype == torch.float32, k
        assert bool(torch.isfinite(v).all()), k
        inputs[k] = v.contiguous()
    a = torch.cat([inputs[f"batch.{t}.action"] for t in range(STEPS)])
    assert float(a.abs().max()) <= 0.99 + 1e-6
    return inputs


# ----------------------------------------------------------------------------- model (functional)
def linear(x, p, name):
    return x @ p[name + ".weight"].T + p[name + ".bias"]


def actor_heads(p, obs):
    h = F.relu(linear(obs, p, "actor.l0"))
    h = F.relu(linear(h, p, "actor.l1"))
    return linear(h, p, "actor.mu"), linear(h, p, "actor.log_std")


def log_one_minus_tanh_sq(u):
    # log(1 - tanh(u)^2) = 2*(log 2 - u - softplus(-2u)), exact identity
    return 2.0 * (LOG_2 - u - F.softplus(-2.0 * u))


def sample(p, obs, eps):
    mu, ls_raw = actor_heads(p, obs)
    ls = torch.clamp(ls_raw, CONFIG["log_std_min"], CONFIG["log_std_max"])
    std = torch.exp(ls)
    u = mu + std * eps
    a = torch.tanh(u)
    gauss = -0.5 * ((u - mu) / std) ** 2 - ls - 0.5 * LOG_2PI
    logp = (gauss - log_one_minus_tanh_sq(u)).sum(dim=-1)
    return a, logp, ls_raw


def critic_ensemble(p, prefix, obs, act):
    x = torch.cat([obs, act], dim=-1)
    outs = []
    for n in range(N_CRITICS):
        h = F.relu(linear(x, p, f"{prefix}.{n}.l0"))
        h = F.relu(linear(h, p, f"{prefix}.{n}.l1"))
        outs.append(linear(h, p, f"{prefix}.{n}.l2"))
    return torch.stack(outs, dim=1)  # (B, N, M)


def quantile_huber_loss(z, y):
    # z: (B,N,M), y: (B,K)
    delta = y[:, None, None, :] - z[:, :, :, None]  # (B,N,M,K)
    absd = delta.abs()
    huber = torch.where(absd > CONFIG["huber_kappa"], absd - 0.5, 0.5 * delta ** 2)
    tau = (2.0 * torch.arange(N_ATOMS, dtype=torch.float64) + 1.0) / (2.0 * N_ATOMS)
    ind = (delta.detach() < 0).to(torch.float64)
    w = (tau[None, None, :, None] - ind).abs()
    return (w * huber).mean()


def critic_loss_fn(p, obs, action, y):
    z = critic_ensemble(p, "critic", obs, action)
    return quantile_huber_loss(z, y), z


def actor_loss_fn(p_actor, p_critic, obs, eps, alpha):
    a, logp, _ = sample(p_actor, obs, eps)
    q = critic_ensemble(p_critic, "critic", obs, a).mean(dim=(1, 2))
    return (alpha * logp - q).mean()


# ----------------------------------------------------------------------------- finite differences
def fd_grad(f, param, idx, h):
    """4-point central difference of scalar f() w.r.t. param.view(-1)[idx]."""
    flat = param.data.view(-1)
    orig = flat[idx].item()
    vals = {}
    for s in (-2, -1, 1, 2):
        flat[idx] = orig + s * h
        vals[s] = f()
    flat[idx] = orig
    return (8.0 * (vals[1] - vals[-1]) - (vals[2] - vals[-2])) / (12.0 * h)


def check_grads(label, f, params, grads, rng, per_tensor=4, h=1e-4, tol=1e-6, floor=1e-4):
    print(f"finite-difference check: {label} (h={h}, 4-point stencil)")
    worst = 0.0
    n_checked = 0
    for name, prm in params.items():
        g = grads[name].reshape(-1)
        n = g.numel()
        idxs = rng.choice(n, size=min(per_tensor, n), replace=False)
        parts = []
        for idx in idxs:
            idx = int(idx)
            a = g[idx].item()
            b = fd_grad(f, prm, idx, h)
            denom = max(abs(a), abs(b))
            if denom < floor:  # (near-)zero gradient: absolute check
                err = abs(a - b)
                ok = err < tol * floor
                parts.append(f"[{idx}] ad={a:+.3e} fd={b:+.3e} abs={err:.1e}")
            else:
                err = abs(a - b) / denom
                ok = err < tol
                worst = max(worst, err)
                parts.append(f"[{idx}] ad={a:+.6e} fd={b:+.6e} rel={err:.1e}")
            n_checked += 1
            assert ok, f"gradient mismatch {label} {name}[{idx}]: autograd {a} vs fd {b}"
        print(f"  {name:26s} " + "  ".join(parts))
    print(f"  -> {n_checked} entries OK, worst rel err {worst:.2e}")
    return worst


# ----------------------------------------------------------------------------- main
def main():
    torch.set_default_dtype(torch.float64)
    inputs = make_inputs()

    def f64(name):
        return inputs[name].to(torch.float64).clone()

    actor = {k: f64(k).requires_grad_(True) for k in inputs if k.startswith("actor.")}
    critic = {k: f64(k).requires_grad_(True) for k in inputs if k.startswith("critic.")}
    target = {k: f64(k) for k in inputs if k.startswith("critic_target.")}
    log_alpha = f64("log_alpha").requires_grad_(True)
    gamma = float(inputs["gamma"].item())
    velocity = float(inputs["velocity"].item())

    betas = tuple(CONFIG["adam_betas"])
    adam_kw = dict(betas=betas, eps=CONFIG["adam_eps"], weight_decay=0.0,
                   foreach=False, fused=False)
    opt_actor = torch.optim.Adam(list(actor.values()), lr=CONFIG["lr_actor"], **adam_kw)
    opt_critic = torch.optim.Adam(list(critic.values()), lr=CONFIG["lr_critic"], **adam_kw)
    opt_alpha = torch.optim.Adam([log_alpha], lr=CONFIG["lr_alpha"], **adam_kw)

    out = {}
    scal = []
    clamp_report = []
    fd_rng = np.random.default_rng(12345)
    fd_worst = {}

    for t in range(STEPS):
        obs = f64(f"batch.{t}.obs")
        action = f64(f"batch.{t}.action")
        reward = f64(f"batch.{t}.reward")
        next_obs = f64(f"batch.{t}.next_obs")
        term = f64(f"batch.{t}.terminated")
        eps_pi = f64(f"noise.{t}.pi")
        eps_next = f64(f"noise.{t}.next")

        # 1. policy sample at obs (kept in graph)
        a_pi, logp_pi, ls_raw_pi = sample(actor, obs, eps_pi)
        entropy = float((-logp_pi.detach()).mean())

        # 2. temperature
        alpha = math.exp(log_alpha.item())
        opt_alpha.zero_grad(set_to_none=True)
        j_alpha = (log_alpha * (-logp_pi.detach() - CONFIG["target_entropy"])).mean()
        j_alpha.backward()
        if t == 0:
            out["grad.0.log_alpha"] = log_alpha.grad.detach().clone()
            analytic = float((-logp_pi.detach() - CONFIG["target_entropy"]).mean())
            assert abs(analytic - log_alpha.grad.item()) < 1e-14
        opt_alpha.step()
        j_alpha_val = float(j_alpha.item())

        # 3. entropy-guided discount
        velocity = CONFIG["omega"] * velocity + CONFIG["eta"] * j_alpha_val
        gamma = min(max(gamma + velocity, CONFIG["gamma_min"]), CONFIG["gamma_max"])

        # 4. target
        with torch.no_grad():
            a_next, logp_next, ls_raw_next = sample(actor, next_obs, eps_next)
            zt = critic_ensemble(target, "critic_target", next_obs, a_next).reshape(BATCH, -1)
            zt_sorted, _ = torch.sort(zt, dim=1)
            zkept = zt_sorted[:, :K_KEEP]
            y = reward[:, None] + (1.0 - term[:, None]) * gamma * (
                zkept - alpha * logp_next[:, None])

        for where, lr in (("obs", ls_raw_pi), ("next_obs", ls_raw_next)):
            lr = lr.detach()
            n_hi = int((lr > CONFIG["log_std_max"]).sum())
            n_lo = int((lr < CONFIG["log_std_min"]).sum())
            clamp_report.append(f"step {t} {where:8s}: {n_hi} of {lr.numel()} log_std entries "
                                f"clamped at max, {n_lo} at min (per dim: "
                                f"{(lr > CONFIG['log_std_max']).sum(0).tolist()})")

        # 5. critic update
        opt_critic.zero_grad(set_to_none=True)
        c_loss, z = critic_loss_fn(critic, obs, action, y)
        c_loss.backward()
        if t == 0:
            for k, p in critic.items():
                out[f"grad.0.{k}"] = p.grad.detach().clone()

            def f_c():
                with torch.no_grad():
                    return float(critic_loss_fn(critic, obs, action, y)[0])

            fd_worst["critic_loss"] = check_grads(
                "critic loss w.r.t. critic params", f_c, critic,
                {k: p.grad for k, p in critic.items()}, fd_rng)
        opt_critic.step()

        # 6. actor update with the updated critics (critic params not updated here)
        opt_actor.zero_grad(set_to_none=True)
        q = critic_ensemble({k: v.detach() for k, v in critic.items()}, "critic",
                            obs, a_pi).mean(dim=(1, 2))
        a_loss = (alpha * logp_pi - q).mean()
        a_loss.backward()
        if t == 0:
            for k, p in actor.items():
                out[f"grad.0.{k}"] = p.grad.detach().clone()
            crit_det = {k: v.detach() for k, v in critic.items()}

            def f_a():
                with torch.no_grad():
                    return float(actor_loss_fn(actor, crit_det, obs, eps_pi, alpha))

            assert abs(f_a() - a_loss.item()) < 1e-14
            fd_worst["actor_loss"] = check_grads(
                "actor loss w.r.t. actor params", f_a, actor,
                {k: p.grad for k, p in actor.items()}, fd_rng)
        opt_actor.step()

        # 7. Polyak
        with torch.no_grad():
            for k, p in critic.items():
                tk = "critic_target." + k[len("critic."):]
                target[tk] = (1.0 - CONFIG["tau"]) * target[tk] + CONFIG["tau"] * p.detach()

        def s1(x):
            return torch.tensor([float(x)], dtype=torch.float64)

        step_scal = {
            "alpha_loss": j_alpha_val,
            "critic_loss": float(c_loss.item()),
            "actor_loss": float(a_loss.item()),
            "entropy": entropy,
            "log_alpha": float(log_alpha.item()),
            "gamma": gamma,
            "velocity": velocity,
            "alpha_used": alpha,
        }
        for k in ["alpha_loss", "critic_loss", "actor_loss", "entropy", "log_alpha",
                  "gamma", "velocity"]:
            out[f"out.{t}.{k}"] = s1(step_scal[k])
        out[f"out.{t}.log_prob"] = logp_pi.detach().clone()
        out[f"out.{t}.next_log_prob"] = logp_next.detach().clone()
        out[f"out.{t}.action_pi"] = a_pi.detach().clone()
        out[f"out.{t}.target"] = y.detach().clone()
        out[f"out.{t}.current"] = z.detach().clone()
        scal.append(step_scal)

    # finals
    for k, p in actor.items():
        out[f"final.{k}"] = p.detach().clone()
    for k, p in critic.items():
        out[f"final.{k}"] = p.detach().clone()
    for k, p in target.items():
        out[f"final.{k}"] = p.detach().clone()
    out["final.log_alpha"] = log_alpha.detach().clone()
    out["final.gamma"] = torch.tensor([gamma], dtype=torch.float64)
    out["final.velocity"] = torch.tensor([velocity], dtype=torch.float64)
    st = opt_critic.state[critic["critic.0.l1.weight"]]
    assert int(st["step"]) == STEPS
    out["final.adam.critic.0.l1.weight.m"] = st["exp_avg"].detach().clone()
    out["final.adam.critic.0.l1.weight.v"] = st["exp_avg_sq"].detach().clone()

    print("log_std clamping (raw log_std > 2 gets clamped, zero gradient):")
    for line in clamp_report:
        print("  " + line)

    for k, v in out.items():
        assert v.dtype == torch.float64, k
        assert bool(torch.isfinite(v).all()), k
    tensors = dict(inputs)
    for k, v in out.items():
        assert k not in tensors, k
        tensors[k] = v.contiguous()

    os.makedirs(FIXTURE_DIR, exist_ok=True)
    st_path = os.path.join(FIXTURE_DIR, "tqc_golden.safetensors")
    js_path = os.path.join(FIXTURE_DIR, "tqc_golden.json")
    # One metadata key only: safetensors writes metadata from a hash map, so with
    # several keys their order (and the file's bytes) would change from run to run.
    save_file(tensors, st_path, metadata={
        "generator": "tools/golden/tqc_golden.py; inputs F32 (exact float32 values), "
                     "outputs F64; see tqc_golden.json",
    })

    os.chmod(st_path, 0o644)

    doc = {
        "generator": "tools/golden/tqc_golden.py",
        "regenerate": ".cache/venvs/torch/bin/python tools/golden/tqc_golden.py",
        "torch_version": torch.__version__,
        "seed": SEED,
        "config": CONFIG,
        "initial": {
            "log_alpha": f32_exact(NOMINAL_SCALARS["log_alpha"]),
            "gamma": f32_exact(NOMINAL_SCALARS["gamma"]),
            "velocity": f32_exact(NOMINAL_SCALARS["velocity"]),
            "nominal": NOMINAL_SCALARS,
            "note": "initial scalars are the float32 roundings of the nominal values "
                    "(stored as F32 tensors log_alpha, gamma, velocity)",
        },
        "steps": scal,
        "final": {
            "log_alpha": float(log_alpha.item()),
            "gamma": gamma,
            "velocity": velocity,
        },
        "fd_check_worst_rel_err": fd_worst,
        "log_std_clamping": clamp_report,
        "tensors": {k: {"dtype": "F32" if v.dtype == torch.float32 else "F64",
                        "shape": list(v.shape)} for k, v in sorted(tensors.items())},
    }
    with open(js_path, "w") as fh:
        json.dump(doc, fh, indent=1)
        fh.write("\n")

    print("per-step scalars:")
    for t, s in enumerate(scal):
        print(f"  step {t}: " + ", ".join(f"{k}={v:.12g}" for k, v in s.items()))
    for pth in (st_path, js_path):
        print(f"wrote {os.path.relpath(pth, ROOT)} ({os.path.getsize(pth)} bytes)")
    total = os.path.getsize(st_path) + os.path.getsize(js_path)
    assert total < 300_000, total


if __name__ == "__main__":
    sys.exit(main())
