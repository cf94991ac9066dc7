#!/usr/bin/env bash
# Learning parity on fetch:push: egtqc against sb3-contrib's TQC + HER with the same settings,
# as a pool of one-thread runs, two at once (BENCHMARKS.md, "Several runs on one machine").
#
#   bench/learning/parity.sh a [SEEDS...]    # egtqc's shipped Fetch settings (push-a.toml)
#   bench/learning/parity.sh b [SEEDS...]    # the RL Zoo's: 3×512 nets, batch 512, the time
#                                            # feature (push-b.toml)
#   bench/learning/parity.sh a-norm [SEEDS...]  # egtqc only: (a) with observation normalization
#   bench/learning/parity.sh b-no-tf [SEEDS...] # egtqc only: (b) without the time feature
#   bench/learning/parity.sh --one SETTING IMPL SEED   # one run (IMPL: egtqc or sb3), for
#                                                     # chains of runs in a fixed order
#
# Runs go to runs/parity/<setting>/<egtqc|sb3>/<seed>/; a finished run (summary.json) is
# skipped and an interrupted one resumes from its checkpoint, so the same command continues the
# grid on any machine. bench/learning/figure.py draws the curves from what is there.
# Needs `cargo build --release -p egtqc_cli` and `cargo xtask provision --learning`.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
one=()
if [ "${1:-}" = --one ]; then
    one=("$3" "$4")
    set -- "$2"
fi
setting=${1:?usage: parity.sh a|b|a-norm|b-no-tf [SEEDS...]}
shift
seeds=("${@:-0 1 2}")
read -r -a seeds <<<"${seeds[*]}"
case $setting in
a) sb3_flags=(--hidden 256,256 --batch 256) ;;
# (b)'s reference takes hours a seed on one core: it saves its progress more often.
b) sb3_flags=(--hidden 512,512,512 --batch 512 --time-feature --checkpoint-interval 10000) ;;
a-norm | b-no-tf) sb3_flags=() ;;  # egtqc's ablations: no reference runs
*) echo "unknown setting $setting (a, b, a-norm or b-no-tf)" >&2; exit 2 ;;
esac
echo 19 >/proc/self/autogroup 2>/dev/null || true
root=runs/parity/$setting
egtqc=${EGTQC:-target/release/egtqc}
python=.cache/venvs/learning/bin/python
[ -x "$egtqc" ] || { echo "build first: cargo build --release -p egtqc_cli" >&2; exit 1; }
[ -x "$python" ] || { echo "provision first: cargo xtask provision --learning" >&2; exit 1; }

# One job per line: "<impl> <seed>". The reference's first run goes first, then egtqc's (each
# a fraction of its time), then the reference's other seeds: both curves appear early.
jobs() {
    if [ "$setting" = a-norm ] || [ "$setting" = b-no-tf ]; then
        for s in "${seeds[@]}"; do echo "egtqc $s"; done
        return
    fi
    echo "sb3 ${seeds[0]}"
    for s in "${seeds[@]}"; do echo "egtqc $s"; done
    for s in "${seeds[@]:1}"; do echo "sb3 $s"; done
}

run() {
    local impl=$1 seed=$2 out=$root/$1/$2
    [ -f "$out/summary.json" ] && return 0
    mkdir -p "$out"
    echo "$(date -u +%H:%M:%S) start $setting/$impl/$seed"
    local rc=0
    if [ "$impl" = egtqc ]; then
        local resume=()
        [ -d "$out/checkpoint" ] && resume=(--resume)
        "$egtqc" train --config "bench/learning/push-$setting.toml" --seed "$seed" --out "$out" \
            --no-progress "${resume[@]}" >>"$out/log.txt" 2>&1 || rc=$?
    else
        "$python" bench/learning/sb3_her.py --task FetchPush-v4 --seed "$seed" --steps 100000 \
            --gamma 0.98 --eval-interval 5000 --eval-episodes 50 --learning-starts 1000 \
            "${sb3_flags[@]}" --out "$out" >>"$out/log.txt" 2>&1 || rc=$?
    fi
    if [ -f "$out/summary.json" ]; then
        echo "$(date -u +%H:%M:%S) done  $setting/$impl/$seed"
    else
        echo "$(date -u +%H:%M:%S) stopped $setting/$impl/$seed (status $rc; $out/log.txt says why; the same command resumes it)"
    fi
}
if [ ${#one[@]} -gt 0 ]; then
    run "${one[@]}"
    exit
fi
export -f run
export root setting egtqc python
export sb3_flags_str="${sb3_flags[*]}"
jobs | xargs -P 2 -L 1 bash -c 'read -r -a sb3_flags <<<"$sb3_flags_str"; run "$@"' _
