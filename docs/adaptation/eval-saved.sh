#!/bin/bash
# Scores the policies online sessions ended with, offline and bit-reproducibly: each saved
# checkpoint (a session's `save_directory`, e.g. runs/adapt11/learn-s0-online) runs EPISODES
# deterministic episodes (default 100, seed 100) on the shifted robot, beside the checkpoint
# the sessions started from on the nominal and on the shifted robot. Far more episodes than a
# session's frozen window holds, so one fall moves the score by 1/EPISODES, not by a tenth.
#   docs/adaptation/eval-saved.sh START_CHECKPOINT DYNAMICS SAVED... > saved.csv
# CSV: checkpoint, dynamics, episodes, score (success rate on goal tasks, mean return
# otherwise), median return, falls (episodes below half the nominal mean return; return tasks
# only), recovered (the share of the shift's loss of score the policy gets back).
set -eu
start=$1; dyn=$2; shift 2
B=${EGTQC:-target/release}
score() { # checkpoint dynamics
  RUST_BACKTRACE=0 "$B/egtqc" eval "$1" --episodes "${EPISODES:-100}" --seed 100 \
    --dynamics "$2" --json
  echo
}
summary=$(cat <<'PY'
import json, statistics, sys
runs = [json.loads(line) for line in sys.stdin if line.strip()]
def score(r):  # success rate on goal tasks, mean return otherwise
    return r["mean_return"] if r["success_rate"] is None else r["success_rate"]
top, low = score(runs[0]), score(runs[1])
print("checkpoint,dynamics,episodes,score,median_return,falls,recovered")
for i, r in enumerate(runs):
    rets = r["returns"]
    # A fall: an episode below half the nominal mean return (return tasks only).
    falls = "" if r["success_rate"] is not None else sum(x < top / 2 for x in rets)
    recovered = "" if i == 0 else f"{(score(r) - low) / (top - low):.3f}"
    print(f"{r['checkpoint']},{r['dynamics']},{len(rets)},{score(r):.4g},"
          f"{statistics.median(rets):.1f},{falls},{recovered}")
PY
)
{ score "$start" none; score "$start" "$dyn"; for s in "$@"; do score "$s" "$dyn"; done; } |
  python3 -c "$summary"
