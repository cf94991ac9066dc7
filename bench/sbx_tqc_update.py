"""Training throughput of sbx's (JAX/XLA) TQC.train() on CPU, Hopper-like shapes.

The JAX counterpart of sb3_tqc_update.py: gradient updates per second of the real
`sbx.TQC.train(gradient_steps, batch_size)` (sbx-rl, the JAX Stable Baselines), whose
gradient steps run inside one jitted `jax.lax.fori_loop`. Same model as the sb3-contrib
script: batch 256, net_arch [256, 256] for actor and critics, 25 quantiles per critic,
2 top quantiles dropped per net, automatic entropy coefficient, Adam, Polyak update; the
same Hopper-shaped dummy environment (obs Box(11,), action Box(-1, 1, (3,)), no MuJoCo)
and the same 10_000 random transitions in the replay buffer.

sbx's TQC has exactly two critics (`qf1_state`, `qf2_state`); its `n_critics` only changes
how many quantiles are kept, so --critics must be 2.

Compilation is kept out of the timing: `train` compiles once per distinct
`gradient_steps`, so all calls use one chunk size C (30 by default, or the largest
divisor of --updates not above it). ceil(W / C) untimed calls (at least one: it compiles)
warm up, then K / C calls of train(C) are timed with `time.perf_counter`. Each call ends
with `.item()` on its losses (sbx's logger does that), so the device work is finished
when the clock stops.

Threads: before JAX is imported the process is pinned to T CPUs
(`os.sched_setaffinity`; XLA sizes its CPU thread pool from the affinity mask, and the
kernel enforces it) and XLA_FLAGS gets `--xla_cpu_multi_thread_eigen=true|false
intra_op_parallelism_threads=T`; OMP/MKL/OpenBLAS threads and torch (which
stable-baselines3 imports) are set to T too.

Usage (from the repository root, with the bench venv):

    .cache/venvs/torch/bin/python bench/sbx_tqc_update.py --threads 2
    .cache/venvs/torch/bin/python bench/sbx_tqc_update.py --json

With --json exactly one JSON object is printed on stdout:
{"impl": "sbx", "critics": 2, "threads": T, "batch": 256, "updates": K,
 "updates_per_s": ..., "peak_rss_mb": ..., "jax": ..., "jaxlib": ..., "sbx": ..., ...}
"""

import argparse
import json
import math
import os
import resource
import sys
import tempfile
import time

CHUNK = 30


def limit_threads(threads):
    """Pins the process to `threads` CPUs and sets the thread knobs; call before importing JAX."""
    cpus = sorted(os.sched_getaffinity(0))
    if threads > len(cpus):
        raise SystemExit(f"--threads {threads}: only {len(cpus)} CPU(s) are available")
    os.sched_setaffinity(0, cpus[:threads])
    multi = "true" if threads > 1 else "false"
    flags = os.environ.get("XLA_FLAGS", "")
    # The often-quoted recipe. jaxlib 0.10.2 accepts both, but neither bounds the threads
    # (measured: a jitted matmul loop kept both CPUs busy with `=false` and with `=1`); the
    # affinity mask above does.
    os.environ["XLA_FLAGS"] = (
        f"{flags} --xla_cpu_multi_thread_eigen={multi} intra_op_parallelism_threads={threads}"
    ).strip()
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    return cpus[:threads]


def chunk_size(updates, largest=CHUNK):
    """The largest divisor of `updates` that is at most `largest`."""
    for c in range(min(largest, updates), 0, -1):
        if updates % c == 0:
            return c
    return 1


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--critics", type=int, default=2, help="number of critics N (sbx: only 2)")
    ap.add_argument("--threads", type=int, default=2, help="CPUs the process may use (default 2)")
    ap.add_argument("--updates", type=int, default=300, help="timed gradient steps K (default 300)")
    ap.add_argument("--warmup", type=int, default=30, help="untimed warm-up gradient steps (default 30)")
    ap.add_argument("--chunk", type=int, default=CHUNK, help=f"gradient steps per train() call (default {CHUNK})")
    ap.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    args = ap.parse_args(argv)
    if args.critics != 2:
        ap.error(
            "sbx's TQC has two critics (qf1_state, qf2_state); its n_critics only changes how "
            "many quantiles are kept, so only --critics 2 measures a real TQC"
        )
    if args.updates < 1 or args.chunk < 1 or args.threads < 1:
        ap.error("--updates, --chunk and --threads must be positive")

    cpus = limit_threads(args.threads)

    import jax
    import jaxlib
    import numpy as np
    import torch

    torch.set_num_threads(args.threads)

    import sbx
    from sbx import TQC
    from stable_baselines3.common.logger import configure

    from sb3_tqc_update import BATCH, BUFFER_SIZE, HopperShapedEnv, fill_replay_buffer

    chunk = chunk_size(args.updates, args.chunk)
    warmup_calls = max(1, math.ceil(args.warmup / chunk))

    env = HopperShapedEnv()
    model = TQC(
        "MlpPolicy",
        env,
        batch_size=BATCH,
        buffer_size=BUFFER_SIZE,
        learning_starts=0,
        top_quantiles_to_drop_per_net=2,
        policy_kwargs=dict(n_critics=args.critics, n_quantiles=25, net_arch=[256, 256]),
        seed=0,
        verbose=0,
    )
    assert model.policy.n_target_quantiles == 46, model.policy.n_target_quantiles
    logdir = tempfile.TemporaryDirectory(prefix="sbx_tqc_bench_")
    model.set_logger(configure(logdir.name, []))
    fill_replay_buffer(model.replay_buffer)

    t0 = time.perf_counter()
    for _ in range(warmup_calls):
        model.train(gradient_steps=chunk, batch_size=BATCH)
    warmup_s = time.perf_counter() - t0

    call_s = []
    for _ in range(args.updates // chunk):
        t = time.perf_counter()
        model.train(gradient_steps=chunk, batch_size=BATCH)
        call_s.append(time.perf_counter() - t)
    jax.block_until_ready(model.policy.actor_state.params)
    elapsed = sum(call_s)
    assert model._n_updates == (warmup_calls + len(call_s)) * chunk

    peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    updates_per_s = args.updates / elapsed
    result = {
        "impl": "sbx",
        "critics": args.critics,
        "threads": args.threads,
        "batch": BATCH,
        "updates": args.updates,
        "updates_per_s": updates_per_s,
        "peak_rss_mb": round(peak_rss_mb, 1),
        "chunk": chunk,
        "warmup_updates": warmup_calls * chunk,
        # The first call's excess over a steady one: tracing and XLA compilation.
        "compile_s": round(warmup_s - warmup_calls * chunk / updates_per_s, 2),
        "best_call_updates_per_s": chunk / min(call_s),
        "cpus": len(cpus),
        "sbx": sbx.__version__,
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "xla_flags": os.environ["XLA_FLAGS"],
        "numpy": np.__version__,
    }
    logdir.cleanup()
    if args.json:
        # allow_nan=False: a NaN or infinity must fail here, not print a token that is not
        # JSON (`cargo xtask bench` reads this with serde_json).
        print(json.dumps(result, allow_nan=False))
    else:
        print(f"sbx {result['sbx']} (jax {result['jax']}): TQC.train, critics={args.critics} "
              f"threads={args.threads} batch={BATCH}: {args.updates} updates in {elapsed:.2f} s "
              f"({len(call_s)} calls of {chunk}) = {updates_per_s:.1f} updates/s, "
              f"compile ≈{result['compile_s']:.1f} s, peak RSS {peak_rss_mb:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
