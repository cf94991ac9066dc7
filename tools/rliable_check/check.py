"""rliable's aggregate estimates of a set of scores, as JSON: the reference `egtqc report` is
checked against (cli/tests/report.rs).

Usage: python check.py SCORES.json

SCORES.json:
    {"reps": 20000, "seed": 0, "confidence": 0.95, "scale": 1000.0,
     "scores": {"eg-tqc": [[run 0 task 0, run 0 task 1, ...], [run 1 ...], ...], ...},
     "pairs": [["eg-tqc", "tqc-0.99"], ...], "reps_of": {"variant": reps, ...}}
Scores are raw; each is divided by `scale` (the normalisation `egtqc report` applies to DMC
returns) before anything else. Every variant has a runs x tasks matrix (rliable's layout).
`reps_of` (optional) gives some variants another number of replicates.

Prints one JSON object:
    {"aggregates": {variant: {metric: {"estimate", "ci", "low_bracket", "high_bracket"}}},
     "probability_of_improvement": {"X>Y": {...same fields...}},
     "consistent": true}
for the metrics iqm, median, mean and optimality_gap. `ci` is rliable's
`get_interval_estimates` (percentile method, `reps` replicates, numpy's global generator seeded
with `seed`); for the probability of improvement the statistic of each replicate is a
vectorised copy of `metrics.probability_of_improvement`, checked equal to it (rliable's own
costs ~10 ms a replicate). The brackets are quantiles of the same bootstrap distribution at p - d and p + d
around each end's probability p, with d = 6 sqrt(p (1 - p) / reps): an independent bootstrap of
as many replicates puts its p-quantile inside the bracket except with negligible probability
(the rank of a p-quantile among `reps` draws is Binomial(reps, p); 6 standard deviations cover
both estimates' errors). `consistent` says that the distribution's own percentiles reproduce
rliable's `ci` and that the vectorised statistic equals rliable's.
"""

import json
import math
import sys

import numpy as np
from rliable import library as rly
from rliable import metrics

METRICS = ["iqm", "median", "mean", "optimality_gap"]


def aggregates(scores):
    return np.array(
        [
            metrics.aggregate_iqm(scores),
            metrics.aggregate_median(scores),
            metrics.aggregate_mean(scores),
            metrics.aggregate_optimality_gap(scores),
        ]
    )


def improvement(x, y):
    return np.array([metrics.probability_of_improvement(x, y)])


def fast_improvement(x, y):
    """`metrics.probability_of_improvement` without scipy's per-call overhead (the bootstrap of
    rliable's own takes ~10 ms a replicate): per task the pairs with x > y plus half the ties
    over nx * ny (1/2 for identical columns), averaged over tasks. `main` checks it against
    rliable's on the data and on replicates."""
    per_task = []
    for t in range(x.shape[1]):
        a, b = x[:, t], y[:, t]
        if np.array_equal(a, b):
            per_task.append(0.5)
            continue
        gt = (a[:, None] > b[None, :]).sum()
        eq = (a[:, None] == b[None, :]).sum()
        per_task.append((gt + 0.5 * eq) / (len(a) * len(b)))
    return np.array([np.mean(per_task)])


def bracket(dist, p, reps):
    d = 6.0 * math.sqrt(p * (1.0 - p) / reps)
    lo, hi = max(p - d, 0.0), min(p + d, 1.0)
    return [float(np.percentile(dist, 100 * lo)), float(np.percentile(dist, 100 * hi))]


def entry(estimate, ci, dist, alpha, reps):
    return {
        "estimate": float(estimate),
        "ci": [float(ci[0]), float(ci[1])],
        "low_bracket": bracket(dist, alpha, reps),
        "high_bracket": bracket(dist, 1.0 - alpha, reps),
    }


def estimates(data, func, bootstrap, reps, seed, alpha, size):
    """rliable's point estimate and percentile interval — the body of
    `rly.get_interval_estimates` for one key — and the bootstrap distribution behind them."""
    np.random.seed(seed)
    bs = bootstrap(*data)
    point = func(*data)
    interval = bs.conf_int(func, reps=reps, size=size, method="percentile")
    dist = bs._results  # the replicates conf_int just drew (arch keeps them)
    again = np.percentile(dist, [100 * alpha, 100 * (1 - alpha)], axis=0)
    consistent = bool(np.allclose(again, interval, rtol=0, atol=1e-12))
    return point, interval, dist, consistent


def fast_is_rliable(x, y, seed):
    """`fast_improvement` equals rliable's function on the data and on 100 replicates."""
    same = abs(fast_improvement(x, y)[0] - improvement(x, y)[0]) < 1e-12
    np.random.seed(seed)
    bs = rly.StratifiedIndependentBootstrap(x, y)
    for i, (pos, _) in enumerate(bs.bootstrap(100)):
        same &= abs(fast_improvement(*pos)[0] - improvement(*pos)[0]) < 1e-12
    return bool(same)


def main():
    with open(sys.argv[1]) as f:
        spec = json.load(f)
    reps, seed, size = spec["reps"], spec["seed"], spec["confidence"]
    alpha = (1.0 - size) / 2.0
    scores = {
        v: np.asarray(m, dtype=np.float64) / spec["scale"] for v, m in spec["scores"].items()
    }
    out = {"aggregates": {}, "probability_of_improvement": {}, "consistent": True}
    for v, s in scores.items():
        r = spec.get("reps_of", {}).get(v, reps)
        point, ci, dist, ok = estimates(
            [s], aggregates, rly.StratifiedBootstrap, r, seed, alpha, size
        )
        out["consistent"] &= ok
        out["aggregates"][v] = {
            m: entry(point[i], ci[:, i], dist[:, i], alpha, r) for i, m in enumerate(METRICS)
        }
    for x, y in spec["pairs"]:
        key = f"{x}>{y}"
        data = [scores[x], scores[y]]
        _, ci, dist, ok = estimates(
            data, fast_improvement, rly.StratifiedIndependentBootstrap, reps, seed, alpha, size
        )
        out["consistent"] &= ok and fast_is_rliable(*data, seed)
        point = metrics.probability_of_improvement(*data)
        out["probability_of_improvement"][key] = entry(point, ci[:, 0], dist[:, 0], alpha, reps)
    json.dump(out, sys.stdout)
    print()


if __name__ == "__main__":
    main()
