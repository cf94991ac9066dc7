#!/bin/bash
# zoo/serve.sh NAME SECONDS [DOMAIN]: serves zoo/NAME by the policy node over DDS to sim_bridge
# (loopback, lockstep, bridge seed 1000, deterministic actions, learning off, nothing written
# beside the zoo's checkpoint) for SECONDS, records the bridge, and scores its complete episodes
# with `egtqc bag eval`: how the entries' "served" numbers in zoo/README.md were measured.
# Writes zoo/NAME/served.json (the bag eval JSON); the bag itself stays in runs/zoo-serve/NAME.
# Compare with zoo/NAME/eval.json (`egtqc eval`, in-process, same task and policy).
set -euo pipefail
name=$1; seconds=$2; domain=${3:-77}
B=${BIN:-target/release}
dst=zoo/$name
task=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["task"]["name"])' "$dst/checkpoint/meta.json")
out=runs/zoo-serve/$name
rm -rf "$out"; mkdir -p "$out"
export ROS_DOMAIN_ID=$domain
"$B/sim_bridge" --task "$task" --fast --seed 1000 --record "$out/bridge" --duration "$seconds" \
    >"$out/bridge.log" 2>&1 &
bridge=$!
# The node starts after the bridge's participant is up; the bridge free-runs until the first
# command, so its first (partial) episodes are left out by bag eval's completeness rule below.
sleep 2
"$B/egtqc_node" --checkpoint "$dst/checkpoint" --duration "$((seconds - 3))" --ros-args \
    -p learning:=false -p deterministic:=true -p save_on_exit:=false -p autosave_seconds:=0 \
    >"$out/node.log" 2>&1
wait "$bridge"
"$B/egtqc" bag eval "$out/bridge" --task "$task" --json >"$out/bag-eval.json"
python3 - "$out/bag-eval.json" "$dst/served.json" "$dst/eval.json" <<'EOF'
import json, math, statistics, sys
bag = json.load(open(sys.argv[1]))
# Complete episodes the node drove from their first step: ended by the time limit (or a
# terminal state), begun at step 0, with every step commanded (no free-run zeros).
eps = [e for e in bag["episodes"] if e["first_step"] == 0 and e["end"] != "cut"]
driven = [e for e in eps if e["episode"] > 0]
rets = [e["return"] for e in driven]
succ = [e["success"] for e in driven if e.get("success") is not None]
served = {
    "episodes": len(driven),
    "mean_return": statistics.fmean(rets),
    "std_return": statistics.pstdev(rets),
    "success_rate": (sum(succ) / len(succ)) if succ else None,
}
json.dump(served, open(sys.argv[2], "w"), indent=2)
ref = json.load(open(sys.argv[3]))
n = len(ref["returns"]) if "returns" in ref else ref.get("episodes", 0)
half = 1.96 * ref["std_return"] / math.sqrt(max(n, 1))
print(f"served: {served['episodes']} episodes, return {served['mean_return']:.2f} ± "
      f"{served['std_return']:.2f}, success {served['success_rate']}")
print(f"eval:   return {ref['mean_return']:.2f} ± {ref['std_return']:.2f} (95 % of the mean ± {half:.2f}),"
      f" success {ref.get('success_rate')}")
EOF
