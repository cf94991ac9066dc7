#!/bin/bash
# The fleet measurement of BENCHMARKS.md ("A fleet"): K = 1, 2, 4 robots with the same
# dynamics shift feed one fleet learner (launch_configs/fleet.launch.yaml, real time), against
# the single-robot references of the adaptation measurement (the policy on the nominal robot
# and on the shifted one, learning off).
#   docs/fleet/run.sh OUT [CHECKPOINT] [DYNAMICS]
# defaults: the zoo's fetch:reach policy and actuator_gain=3 (what docs/adaptation measured).
# Writes OUT/{nominal,control}/ and OUT/fleet-K/robotk/ (bags), OUT/fleet-K.log (the
# learner's summary is its line with "egtqc_learner"), OUT/compare-K/ (egtqc bag adaptation
# over the K robots' bags) and OUT/fleet.csv (one row per K).
# SECONDS_K overrides each K's duration ("1:150 2:100 4:80" by default).
set -eu
out=$1
ckpt=${2:-zoo/fetch-reach/checkpoint}
dyn=${3:-actuator_gain=3}
B=${EGTQC:-target/release}
here=$(dirname "$0")/../../launch_configs
mkdir -p "$out"
rm -rf "$out"/nominal "$out"/control
ROS_DOMAIN_ID=181 "$B/egtqc" launch "$here/adaptation.launch.yaml" checkpoint:="$ckpt" \
  task:=fetch:reach dynamics:=none learning:=false duration:=70 record:="$out/nominal" \
  > "$out/nominal.log" 2>&1 &
ROS_DOMAIN_ID=182 "$B/egtqc" launch "$here/adaptation.launch.yaml" checkpoint:="$ckpt" \
  task:=fetch:reach dynamics:="$dyn" learning:=false duration:=70 record:="$out/control" \
  > "$out/control.log" 2>&1
wait
echo "robots,seconds,stored,updates,transitions_per_s,updates_per_s,updates_per_transition,recovered_mean,transitions_to_80_per_robot,versions" > "$out/fleet.csv"
for pair in ${SECONDS_K:-1:150 2:100 4:80}; do
  k=${pair%%:*}; secs=${pair##*:}
  rm -rf "$out/fleet-$k"
  ROS_DOMAIN_ID=183 "$B/egtqc" launch "$here/fleet.launch.yaml" robots:="$k" checkpoint:="$ckpt" \
    task:=fetch:reach dynamics:="$dyn" duration:="$secs" record:="$out/fleet-$k" \
    > "$out/fleet-$k.log" 2>&1
  adapted=()
  for ((r = 0; r < k; r++)); do adapted+=("$out/fleet-$k/robot$r"); done
  "$B/egtqc" bag adaptation --nominal "$out/nominal" --shifted "$out/control" \
    --adapted "${adapted[@]}" --task fetch:reach --window 20 --out "$out/compare-$k" --json \
    > "$out/compare-$k.json"
  python3 - "$out" "$k" "$secs" <<'PY' >> "$out/fleet.csv"
import json, sys
out, k, secs = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
line = next(l for l in open(f"{out}/fleet-{k}.log") if '"node":"egtqc_learner"' in l)
s = json.loads(line[line.index("{"):])
stored = sum(r["stored"] for r in s["robots"].values())
cmp = json.load(open(f"{out}/compare-{k}.json"))
adapted = [x for x in cmp["sessions"] if x["role"] == "adapted"]
rec = sum(x["recovered"] for x in adapted) / len(adapted)
t80 = [x.get("transitions_to_target") for x in adapted]
t80s = "/".join("-" if t is None else str(t) for t in t80)
print(f"{k},{secs:.0f},{stored},{s['updates']},{stored/secs:.1f},{s['updates']/secs:.1f},"
      f"{s['updates']/max(stored,1):.2f},{rec:.3f},{t80s},{s['versions_published']}")
PY
  tail -n 1 "$out/fleet.csv"
done
