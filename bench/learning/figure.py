"""Learning parity, collected and drawn: egtqc against sb3-contrib on the same task and settings.

    .cache/venvs/learning/bin/python bench/learning/figure.py a [--runs runs/parity] \\
        [--out docs/parity]

1. Collects every run of `runs/parity/<setting>/<impl>/<seed>/` into the small committed
   files `docs/parity/push-<setting>/<impl>-<seed>.csv` (step, success, mean_return, wall_s:
   one row per evaluation; egtqc's come from its `metrics.jsonl`, sb3's from `evals.csv`),
   leaving committed files of runs no longer in `runs/` as they are;
2. summarises them in `docs/parity/push-<setting>/summary.csv` and `summary.txt`: per seed
   the final success (the last evaluation), the area under the success curve (the mean over
   all evaluations, so 1.0 is "solved from the first evaluation") and the wall time, whether
   the run has finished, and for each implementation the mean and the 95 % t-interval over
   seeds; then whether egtqc's means lie inside the reference's interval, or above it;
3. draws `docs/figures/push-parity-<setting>.png`: the success curves, mean over seeds with
   a band of ± one standard error, each implementation's seeds thin behind it.

Only finished runs count in the intervals and the verdict; unfinished ones are drawn as far
as they got, dashed.
"""

import argparse
import csv
import json
import math
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# Two-sided 95 % Student-t quantiles by degrees of freedom (1..10).
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228}
IMPLS = {"egtqc": "egtqc (Rust)", "sb3": "sb3-contrib TQC + HER"}
COLORS = {"egtqc": "tab:orange", "sb3": "tab:blue"}


def read_egtqc(run):
    # A run resumed by an egtqc older than 2026-12-24 15:28 UTC kept the evaluations written
    # after its checkpoint and wrote them again (the same values: the resume is bit-exact):
    # one row per step, the later one.
    by_step = {}
    with open(os.path.join(run, "metrics.jsonl")) as f:
        for line in f:
            r = json.loads(line)
            if r.get("kind") == "eval":
                by_step[r["step"]] = (r["step"], r["success_rate"], r["mean_return"], r["wall_s"])
    return [by_step[s] for s in sorted(by_step)]


def read_sb3(run):
    with open(os.path.join(run, "evals.csv")) as f:
        return [(int(r["step"]), float(r["success"]), float(r["mean_return"]), float(r["wall_s"]))
                for r in csv.DictReader(f)]


def collect(runs, out, setting):
    """runs/parity/<setting>/<impl>/<seed> → out/push-<setting>/<impl>-<seed>.csv"""
    folder = os.path.join(out, f"push-{setting}")
    os.makedirs(folder, exist_ok=True)
    base = os.path.join(runs, setting)
    for impl in IMPLS:
        root = os.path.join(base, impl)
        if not os.path.isdir(root):
            continue
        for seed in sorted(os.listdir(root)):
            run = os.path.join(root, seed)
            try:
                rows = read_egtqc(run) if impl == "egtqc" else read_sb3(run)
            except FileNotFoundError:
                continue
            done = os.path.exists(os.path.join(run, "summary.json"))
            path = os.path.join(folder, f"{impl}-{seed}.csv")
            with open(path, "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(["step", "success", "mean_return", "wall_s", "finished"])
                for r in rows:
                    w.writerow([r[0], f"{r[1]:.6f}", f"{r[2]:.6f}", f"{r[3]:.1f}", int(done)])
    return folder


def load(folder):
    """{impl: {seed: (rows, finished)}} from the committed CSVs."""
    out = {}
    for name in sorted(os.listdir(folder)):
        if not name.endswith(".csv") or name.startswith("summary"):
            continue
        impl, seed = name[:-4].rsplit("-", 1)
        with open(os.path.join(folder, name)) as f:
            rows = list(csv.DictReader(f))
        if not rows:
            continue
        curve = [(int(r["step"]), float(r["success"]), float(r["wall_s"])) for r in rows]
        out.setdefault(impl, {})[int(seed)] = (curve, rows[-1]["finished"] == "1")
    return out


def interval(xs):
    n = len(xs)
    if n == 0:
        return (math.nan, math.nan, math.nan)
    m = sum(xs) / n
    if n == 1:
        return (m, math.nan, math.nan)
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1))
    h = T95.get(n - 1, 1.96) * sd / math.sqrt(n)
    # Success rates and their means live in [0, 1]; so does the interval.
    return (m, max(m - h, 0.0), min(m + h, 1.0))


def summarise(data, folder):
    lines, stats = [], {}
    with open(os.path.join(folder, "summary.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["impl", "seed", "finished", "steps", "final_success", "auc", "wall_s"])
        for impl, seeds in sorted(data.items()):
            finals, aucs, walls = [], [], []
            for seed, (curve, done) in sorted(seeds.items()):
                final, auc = curve[-1][1], sum(c[1] for c in curve) / len(curve)
                w.writerow([impl, seed, int(done), curve[-1][0], f"{final:.4f}", f"{auc:.4f}", f"{curve[-1][2]:.0f}"])
                if done:
                    finals.append(final)
                    aucs.append(auc)
                    walls.append(curve[-1][2])
            stats[impl] = {"final": interval(finals), "auc": interval(aucs), "n": len(finals),
                           "wall": sum(walls) / len(walls) if walls else math.nan}
    for impl, s in sorted(stats.items()):
        lines.append(f"{impl}: {s['n']} finished; final success {fmt(s['final'])}, "
                     f"AUC {fmt(s['auc'])}, wall {s['wall']:.0f} s per run")
    if "egtqc" in stats and "sb3" in stats:
        for key in ("final", "auc"):
            m = stats["egtqc"][key][0]
            _, lo, hi = stats["sb3"][key]
            if math.isnan(lo) or math.isnan(m):
                lines.append(f"egtqc's mean {key}: not comparable yet (fewer than two finished "
                             "reference runs)")
                continue
            where = "inside" if lo <= m <= hi else ("above" if m > hi else "below")
            lines.append(f"egtqc's mean {key} {m:.3f} is {where} the reference's 95 % interval")
    with open(os.path.join(folder, "summary.txt"), "w") as f:
        f.write("\n".join(lines) + "\n")
    return lines


def fmt(s):
    m, lo, hi = s
    return f"{m:.3f} [{lo:.3f}, {hi:.3f}]" if not math.isnan(lo) else f"{m:.3f}"


def draw(data, setting, path, title):
    fig, ax = plt.subplots(figsize=(7.5, 4.2), dpi=130)
    for impl, seeds in sorted(data.items()):
        color = COLORS.get(impl, "gray")
        finished = [c for c, d in seeds.values() if d]
        for seed, (curve, done) in sorted(seeds.items()):
            # Without a finished seed to average, the unfinished ones are the curve: drawn
            # stronger and named, so a figure of runs in progress says what it shows.
            label = None if done else f"{IMPLS.get(impl, impl)} seed {seed}, unfinished ({curve[-1][0]:,} steps)"
            ax.plot([c[0] for c in curve], [c[1] for c in curve], color=color,
                    alpha=0.25 if done or finished else 0.8, lw=0.8 if done or finished else 1.4,
                    ls="-" if done else "--", label=label)
        if finished:
            n = min(len(c) for c in finished)
            steps = [finished[0][i][0] for i in range(n)]
            cols = [[c[i][1] for c in finished] for i in range(n)]
            mean = [sum(col) / len(col) for col in cols]
            se = [math.sqrt(sum((x - m) ** 2 for x in col) / max(len(col) - 1, 1) / len(col))
                  for col, m in zip(cols, mean)]
            ax.plot(steps, mean, color=color, lw=2, label=f"{IMPLS.get(impl, impl)} ({len(finished)} seed{'' if len(finished) == 1 else 's'})")
            ax.fill_between(steps, [m - s for m, s in zip(mean, se)], [m + s for m, s in zip(mean, se)],
                            color=color, alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("success rate (50 deterministic episodes)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("setting", choices=["a", "b", "b-no-tf"])
    ap.add_argument("--runs", default="runs/parity")
    ap.add_argument("--out", default="docs/parity")
    ap.add_argument("--figures", default="docs/figures")
    args = ap.parse_args()
    folder = collect(args.runs, args.out, args.setting)
    data = load(folder)
    lines = summarise(data, folder)
    titles = {"a": "fetch:push, egtqc's shipped Fetch settings (2×256, batch 256), TQC γ = 0.98",
              "b": "fetch:push, the RL Zoo's settings (3×512, batch 512, time feature), TQC γ = 0.98",
              "b-no-tf": "fetch:push, the RL Zoo's settings without the time feature, TQC γ = 0.98"}
    os.makedirs(args.figures, exist_ok=True)
    png = os.path.join(args.figures, f"push-parity-{args.setting}.png")
    draw(data, args.setting, png, titles[args.setting])
    print("\n".join(lines))
    print(f"figure: {png}")


if __name__ == "__main__":
    main()
