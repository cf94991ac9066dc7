#!/bin/bash
# The fleet measurement of BENCHMARKS.md ("A fleet"): K = 1, 2, 4 robots with the same
# dynamics shift feed one fleet learner (launch_configs/fleet.launch.yaml, real time), against
# the single-robot references of the adaptation measurement (the policy on the nominal robot
# and on the shifted one, learning off).
#   docs/fleet/run.sh OUT [CHECKPOINT] [DYNAMICS]
# defaults: the zoo's fetch:reach policy and actuator_gain=3 (what docs/adaptation measured).
# Writes OUT/{nominal,control}/ and OUT/fleet-K/robotk/ (bags), OUT/fleet-K.log (the
# learner's summary is its line with "egtqc_learner"), OUT/compare-K/ (egtqc bag adaptation
# over the K robots' bags) and OUT/fleet.csv (one row per K, docs/fleet/row.py).
# SECONDS_K overrides each K's duration ("1:150 2:100 4:80" by default); WINDOW the episodes
# of the moving success mean (default 5: with K robots learning together a robot can be back
# within its first 20 episodes, which a 20-episode window cannot resolve).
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
echo "robots,seconds,stored,updates,skipped_updates,transitions_per_s,updates_per_s,updates_per_transition,recovered_mean,transitions_to_80_per_robot,fleet_transitions_to_80,wall_s_to_80,versions" > "$out/fleet.csv"
for pair in ${SECONDS_K:-1:150 2:100 4:80}; do
  k=${pair%%:*}; secs=${pair##*:}
  rm -rf "$out/fleet-$k"
  ROS_DOMAIN_ID=183 "$B/egtqc" launch "$here/fleet.launch.yaml" robots:="$k" checkpoint:="$ckpt" \
    task:=fetch:reach dynamics:="$dyn" duration:="$secs" record:="$out/fleet-$k" \
    > "$out/fleet-$k.log" 2>&1
  adapted=()
  for ((r = 0; r < k; r++)); do adapted+=("$out/fleet-$k/robot$r"); done
  "$B/egtqc" bag adaptation --nominal "$out/nominal" --shifted "$out/control" \
    --adapted "${adapted[@]}" --task fetch:reach --window "${WINDOW:-5}" --out "$out/compare-$k" --json \
    > "$out/compare-$k.json"
  python3 "$(dirname "$0")/row.py" "$out" "$k" "$secs" "$ckpt" >> "$out/fleet.csv"
  tail -n 1 "$out/fleet.csv"
done
