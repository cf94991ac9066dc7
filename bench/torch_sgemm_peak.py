"""SGEMM ceiling of PyTorch's CPU BLAS (MKL in the x86-64 wheels) on this machine.

The peer of egtqc's own `gemm` ceiling (`sgemm_peak_gflops` of `egtqc bench update
--json`): float32 square products C = A @ B of 256, 512 and 1024 with `torch.mm(out=)`,
best GFLOP/s (2 m^3 flops per product) of several timed runs after a warm-up, for each of
--threads (`torch.set_num_threads(T)`, default 2 and 1). With T = 2 torch splits each
product over two threads; egtqc's 2-thread figure is two single-threaded products running
at once, the way its update uses the cores.

Usage (from the repository root, with the bench venv):

    .cache/venvs/torch/bin/python bench/torch_sgemm_peak.py [--threads 2 1] [--json]

With --json exactly one JSON object is printed on stdout:
{"impl": "torch", "torch": ..., "blas": "mkl", "sizes": [256, 512, 1024],
 "sgemm_peak_gflops_2t": ..., "sgemm_peak_gflops_1t": ...,
 "gflops": {"2": {"256": ..., ...}, "1": {...}}}
"""

import argparse
import json
import re
import sys
import time

SIZES = (256, 512, 1024)
# Repetitions per timed run, so that each run takes roughly 10-50 ms.
REPS = {256: 200, 512: 40, 1024: 6}
RUNS = 5


def blas_name(torch):
    """The BLAS torch was built against (`BLAS_INFO=...` of torch.__config__.show())."""
    m = re.search(r"BLAS_INFO=(\w+)", torch.__config__.show())
    if m:
        return m.group(1)
    return "mkl" if torch.backends.mkl.is_available() else "unknown"


def best_gflops(torch, m, reps, runs=RUNS):
    g = torch.Generator().manual_seed(0)
    a = torch.rand((m, m), generator=g, dtype=torch.float32)
    b = torch.rand((m, m), generator=g, dtype=torch.float32)
    c = torch.empty((m, m), dtype=torch.float32)
    for _ in range(reps):
        torch.mm(a, b, out=c)
    best = 0.0
    for _ in range(runs):
        t = time.perf_counter()
        for _ in range(reps):
            torch.mm(a, b, out=c)
        secs = time.perf_counter() - t
        best = max(best, 2.0 * m**3 * reps / secs / 1e9)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, nargs="+", default=[2, 1], help="torch thread counts (default 2 1)")
    ap.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    args = ap.parse_args(argv)

    import torch

    torch.set_num_interop_threads(1)
    result = {"impl": "torch", "torch": torch.__version__, "blas": blas_name(torch), "sizes": list(SIZES)}
    table = {}
    for t in args.threads:
        torch.set_num_threads(t)
        per = {str(m): round(best_gflops(torch, m, REPS[m]), 1) for m in SIZES}
        table[str(t)] = per
        result[f"sgemm_peak_gflops_{t}t"] = max(per.values())
    result["gflops"] = table
    if args.json:
        # allow_nan=False: a NaN or infinity must fail here, not print a token that is not
        # JSON (`cargo xtask bench` reads this with serde_json).
        print(json.dumps(result, allow_nan=False))
    else:
        for t, per in table.items():
            sizes = ", ".join(f"{m}: {g:.1f}" for m, g in per.items())
            print(f"torch {result['torch']} ({result['blas']}) SGEMM, {t} thread(s): "
                  f"best {max(per.values()):.1f} GFLOP/s ({sizes})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
