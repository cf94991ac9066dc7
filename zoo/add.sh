#!/bin/bash
# zoo/add.sh RUN NAME EPISODES "TITLE": makes zoo/NAME from the finished run folder RUN (how
# every entry here was made; run from the repository root with a current release build).
#   checkpoint/   the run's checkpoint without its experience (`egtqc checkpoint export`:
#                 model.safetensors byte-identical to the run's, no replay.safetensors)
#   run.toml      the run file it trained with (copied; a run without one gets it written by hand,
#                 and cli/tests/zoo.rs checks it equals the checkpoint's configuration)
#   metrics.jsonl, summary.json   the run's training record (so `egtqc plot zoo/NAME` works)
#   eval.json     `egtqc eval --episodes EPISODES --seed 1000 --json`: fresh episodes, not the
#                 ones the trainer evaluated on (seed = the run's seed) and the run was picked by
#   curve.csv     step, eval mean return ± std, success rate (goal tasks), γ_H at each evaluation
#   curve.png     `egtqc plot zoo/NAME` (evaluation return and γ_H against steps)
# command.txt and the row of zoo/README.md are written by hand. EXPORT_FLAGS=--without-optimizer
# leaves the Adam moments out of the checkpoint (what an entry of 3×512 networks needs to fit the
# zoo's budget; online learning from it starts with fresh optimisers).
set -euo pipefail
run=$1; name=$2; episodes=$3; title=$4
E=${EGTQC:-target/release/egtqc}
dst=zoo/$name
mkdir -p "$dst"
# shellcheck disable=SC2086 # EXPORT_FLAGS is a list of flags
"$E" checkpoint export "$run" --out "$dst/checkpoint" ${EXPORT_FLAGS:-}
[ -f "$run/run.toml" ] && cp "$run/run.toml" "$dst/run.toml"
cp "$run/metrics.jsonl" "$run/summary.json" "$dst/"
"$E" eval "$dst" --episodes "$episodes" --seed 1000 --json > "$dst/eval.json"
python3 - "$dst" <<'EOF'
import csv, json, sys
dst = sys.argv[1]
with open(f"{dst}/metrics.jsonl") as f, open(f"{dst}/curve.csv", "w", newline="") as out:
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["step", "eval_mean_return", "eval_std_return", "success_rate", "gamma_h"])
    for line in f:
        r = json.loads(line)
        if r.get("kind") == "eval":
            rate = r.get("success_rate")
            w.writerow([r["step"], r["mean_return"], r["std_return"],
                        "" if rate is None else rate, r["gamma"]])
EOF
"$E" plot "$dst" --title "$title" --out "$dst/curve.png"
du -sh "$dst"
