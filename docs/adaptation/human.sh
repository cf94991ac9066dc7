#!/bin/bash
# A scripted "human" who drives the first episodes of an online-adaptation session, against the
# same session without it (issue 33), as measured in docs/adaptation/fetch-reach-gain3-human/.
#   docs/adaptation/human.sh OUT CHECKPOINT TASK DYNAMICS SECONDS SEEDS...
# e.g. docs/adaptation/human.sh runs/adapt/fetch-reach-gain3-human zoo/fetch-reach/checkpoint \
#        fetch:reach actuator_gain=3 240 0 1
# For each seed, as docs/adaptation/run.sh: `nominal-sK` (unshifted robot, learning off; a fifth
# of the time + 30 s), then at the same time, on ROS domains of their own, `control-sK` (shifted,
# learning off), `learn-sK` (shifted, learning online) and `human-sK`: learn-sK with
# `scripted_human` (tests/src/bin/scripted_human.rs) publishing on /egtqc_policy/intervention a
# proportional controller's action toward the goal for the bridge's episodes 0 … K−1, so that
# the human's steps are applied, stored and learned from. Every session records both nodes.
# HUMAN_EPISODES=K (default 10), GAIN (the controller's, default 0.3) and TIMEOUT (the node's
# intervention_timeout, default 0.15 s, every session) set the human; EGTQC the binary folder,
# LAUNCH_ARGS more launch arguments for every session, WINDOW the comparison's window (20).
# Then `egtqc bag adaptation` with the human and the plain learning sessions both as
# `--adapted` (its learning panel names each by its folder) into OUT/compare, each group alone
# into OUT/compare-human and OUT/compare-learn, `egtqc bag eval` of each human and learning
# session (the human's steps per episode, with --intervention-timeout) into OUT/ROLE-sK-eval
# (and .json), and docs/adaptation/human-summary.py's table of them into OUT/summary.md.
set -eu
out=$1; ckpt=$2; task=$3; dyn=$4; dur=$5; shift 5
B=${EGTQC:-target/release}
L=$(dirname "$0")/../../launch_configs/adaptation.launch.yaml
K=${HUMAN_EPISODES:-10}; timeout=${TIMEOUT:-0.15}
mkdir -p "$out"
session() { # name dynamics learning seconds domain seed checkpoint [launch arguments...]
  local name=$1 dyn=$2 learning=$3 seconds=$4 domain=$5 seed=$6 checkpoint=$7; shift 7
  ROS_DOMAIN_ID=$domain "$B/egtqc" launch "$L" checkpoint:="$checkpoint" task:="$task" \
    dynamics:="$dyn" learning:="$learning" seed:="$seed" record:="$out/$name" \
    duration:="$seconds" save_directory:="$out/$name-online" real_time_factor:="${RTF:-1.0}" \
    intervention_timeout:="$timeout" ${LAUNCH_ARGS:-} "$@" > "$out/$name.log" 2>&1
}
human() { # name domain seconds: the scripted human, started before the session it drives
  ROS_DOMAIN_ID=$2 "$B/scripted_human" --episodes "$K" --gain "${GAIN:-0.3}" \
    --duration "$3" > "$out/$1-human.log" 2>&1
}
for seed in "$@"; do
  rm -rf "$out"/{nominal,control,learn,human}-s"$seed"{,-online,-eval,-eval.json}
  session "nominal-s$seed" none false $((dur / 5 + 30)) $((190 + seed)) "$seed" "$ckpt"
  human "human-s$seed" $((130 + seed)) "$dur" &
  h=$!
  session "control-s$seed" "$dyn" false "$dur" $((170 + seed)) "$seed" "$ckpt" &
  c=$!
  session "learn-s$seed" "$dyn" true "$dur" $((150 + seed)) "$seed" "$ckpt" &
  l=$!
  session "human-s$seed" "$dyn" true "$dur" $((130 + seed)) "$seed" "$ckpt"
  wait "$h" "$c" "$l"
done
group() { for seed in "$@"; do printf '%s\n' "$out/$role-s$seed"; done; }
mapfile -t nominal < <(role=nominal group "$@")
mapfile -t control < <(role=control group "$@")
mapfile -t learn < <(role=learn group "$@")
mapfile -t humans < <(role=human group "$@")
compare() { # folder adapted sessions...
  local dir=$1; shift
  "$B/egtqc" bag adaptation --task "$task" --nominal "${nominal[@]}" --shifted "${control[@]}" \
    --adapted "$@" --window "${WINDOW:-20}" --out "$out/$dir"
}
compare compare "${humans[@]}" "${learn[@]}"
compare compare-human "${humans[@]}" > /dev/null
compare compare-learn "${learn[@]}" > /dev/null
for seed in "$@"; do
  for role in human learn; do
    "$B/egtqc" bag eval "$out/$role-s$seed" --task "$task" --intervention-timeout "$timeout" \
      --out "$out/$role-s$seed-eval" --json > "$out/$role-s$seed-eval.json"
  done
done
python3 "$(dirname "$0")/human-summary.py" "$out" "$K" "${WINDOW:-20}" "$@" | tee "$out/summary.md"
