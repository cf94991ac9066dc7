"""Writes dm_control 1.0.50 `rewards.tolerance` values for the unit tests of
`tasks/src/dmc/tolerance.rs`, as `tasks/tests/fixtures/parity/dmc/tolerance.json`:
a list of `[x, lower, upper, margin, sigmoid, value_at_margin, expected]` (infinite bounds
written as the strings "inf" / "-inf"; floats as `repr`).

Regenerate (from the repository root, with the venv of `reference.py`):

    .cache/venvs/parity/bin/python tools/parity/dmc/tolerance_values.py
"""

import json
import os

from dm_control.utils import rewards

SIGMOIDS = ["gaussian", "hyperbolic", "long_tail", "reciprocal", "cosine", "linear",
            "quadratic", "tanh_squared"]
INF = float("inf")
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "tasks",
                   "tests", "fixtures", "parity", "dmc", "tolerance.json")


def js(v):
  return "inf" if v == INF else "-inf" if v == -INF else float(v)


def main():
  xs = [-3.0, -1.25, -0.5, 0.0, 0.3, 0.999, 1.0, 1.7, 2.5, 4.0]
  configs = [((0.0, 0.0), 1.0), ((0.5, 1.0), 0.8), ((1.2, INF), 0.6), ((-INF, 0.2), 2.0)]
  cases = []
  for sigmoid in SIGMOIDS:
    vams = [0.0, 0.5, 0.1] if sigmoid in ("linear", "quadratic", "cosine") else [0.1, 0.5]
    for vam in vams:
      for (lo, hi), margin in configs:
        for x in xs:
          v = rewards.tolerance(x, (lo, hi), margin, sigmoid, vam)
          cases.append([x, js(lo), js(hi), margin, sigmoid, vam, float(v)])
  # margin == 0: the indicator of the bounds (the sigmoid is ignored).
  for x in [0.59, 0.6, 1.3, 2.0, 2.01]:
    cases.append([x, 0.6, 2.0, 0.0, "gaussian", 0.1, rewards.tolerance(x, (0.6, 2.0))])
  with open(OUT, "w") as f:
    json.dump(cases, f, separators=(",", ":"))
  print(f"{len(cases)} cases -> {OUT}")


if __name__ == "__main__":
  main()
