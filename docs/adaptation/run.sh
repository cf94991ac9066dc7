#!/bin/bash
# Online adaptation sessions, as measured in BENCHMARKS.md ("Online adaptation").
#   docs/adaptation/run.sh OUT CHECKPOINT TASK DYNAMICS SECONDS SEEDS...
# e.g. docs/adaptation/run.sh runs/adapt/fetch-reach-gain3 runs/fetch/checkpoint fetch:reach \
#        actuator_gain=3 500 0 1 2
# For each seed, three sessions of launch_configs/adaptation.launch.yaml, each recording both
# nodes: `nominal-sK` (unshifted robot, learning off; a fifth of the time), then at the same
# time `control-sK` (shifted, learning off) and `learn-sK` (shifted, learning online), on
# ROS domains of their own. Then `egtqc bag adaptation` compares them into OUT/compare.
# RTF=0.5 runs the simulation at half real time (what the learner of dmc:walker-walk needs to
# keep up with one update per transition on two busy cores). EGTQC picks the binary folder,
# LAUNCH_ARGS adds launch arguments to every session (e.g. "recent_fraction:=0.5"), WINDOW
# sets the episodes of the comparison's last window (default 20). FROZEN=S adds a fourth
# session per seed, `frozen-sK`: the policy learn-sK ended with (its saved online checkpoint)
# served for S seconds on the shifted robot with learning off, compared with `--frozen`:
# what was recovered by the end of the budget, without the lag of the moving mean.
# LEARN_ARGS adds launch arguments to the learning sessions only, after LAUNCH_ARGS (the last
# value of an argument wins): e.g. LAUNCH_ARGS="deterministic:=true" LEARN_ARGS="deterministic:=false"
# scores the nominal, control and frozen sessions on the mean action while learn-sK explores.
# Last, eval-saved.sh scores the policy each learning session saved over 100 deterministic
# episodes offline (the frozen sessions' 11 episodes are too few to count rare falls), into
# OUT/compare/saved.csv.
set -eu
out=$1; ckpt=$2; task=$3; dyn=$4; dur=$5; shift 5
B=${EGTQC:-target/release}
L=$(dirname "$0")/../../launch_configs/adaptation.launch.yaml
mkdir -p "$out"
session() { # name dynamics learning seconds domain seed checkpoint [launch arguments...]
  local name=$1 dyn=$2 learning=$3 seconds=$4 domain=$5 seed=$6 checkpoint=$7; shift 7
  ROS_DOMAIN_ID=$domain "$B/egtqc" launch "$L" checkpoint:="$checkpoint" task:="$task" \
    dynamics:="$dyn" learning:="$learning" seed:="$seed" record:="$out/$name" \
    duration:="$seconds" save_directory:="$out/$name-online" real_time_factor:="${RTF:-1.0}" \
    ${LAUNCH_ARGS:-} "$@" > "$out/$name.log" 2>&1
}
for seed in "$@"; do
  rm -rf "$out"/{nominal,control,learn,frozen}-s"$seed"{,-online}
  session "nominal-s$seed" none false $((dur / 5 + 30)) $((190 + seed)) "$seed" "$ckpt"
  session "control-s$seed" "$dyn" false "$dur" $((170 + seed)) "$seed" "$ckpt" &
  session "learn-s$seed" "$dyn" true "$dur" $((150 + seed)) "$seed" "$ckpt" ${LEARN_ARGS:-}
  wait
  if [ "${FROZEN:-0}" -gt 0 ]; then
    session "frozen-s$seed" "$dyn" false "$FROZEN" $((210 + seed)) "$seed" "$out/learn-s$seed-online"
  fi
done
args=()
roles="nominal control learn"; [ "${FROZEN:-0}" -gt 0 ] && roles="$roles frozen"
for role in $roles; do
  case $role in control) flag=shifted ;; learn) flag=adapted ;; *) flag=$role ;; esac
  args+=("--$flag"); for seed in "$@"; do args+=("$out/$role-s$seed"); done
done
"$B/egtqc" bag adaptation --task "$task" "${args[@]}" --window "${WINDOW:-20}" --out "$out/compare"
saved=(); for seed in "$@"; do saved+=("$out/learn-s$seed-online"); done
EGTQC=$B "$(dirname "$0")/eval-saved.sh" "$ckpt" "$dyn" "${saved[@]}" > "$out/compare/saved.csv"
