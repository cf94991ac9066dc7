#!/usr/bin/env python3
"""The numbers of docs/adaptation/human.sh's sessions, from `egtqc bag eval --json` of each.

    docs/adaptation/human-summary.py OUT K WINDOW SEEDS...

For every seed, the human session (OUT/human-sK-eval.json) and the same session without the
human (OUT/learn-sK-eval.json): the human's steps in episodes 0 … K−1 and after, success over
those episodes, over the next WINDOW (the policy's first after the hand-back), the following
WINDOW and the last WINDOW, the failed episodes of the whole session, and the transitions (the
human's included) after which the moving mean over WINDOW of the episodes the policy drove
alone (no intervened step) first reaches 80 % of the way from the control's to the nominal
level, both read from OUT/compare/adaptation.json. In a human session that moving mean cannot
exist before K + WINDOW episodes (1500 transitions of fetch:reach for K = 10, WINDOW = 20),
without the human before WINDOW. Prints Markdown; writes OUT/summary.json.
"""

import json
import sys


def rate(episodes):
    return sum(bool(e["success"]) for e in episodes) / len(episodes) if episodes else None


def to_target(episodes, target, window):
    """Transitions at the end of the episode where the policy's moving mean reaches target."""
    transitions, policy = 0, []
    for e in episodes:
        transitions += e["length"]
        if e.get("interventions"):
            continue
        policy.append(bool(e["success"]))
        if len(policy) >= window and sum(policy[-window:]) / window >= target:
            return transitions
    return None


def main():
    out, k, window, seeds = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]
    compare = json.load(open(f"{out}/compare/adaptation.json"))
    nominal, shifted = compare["nominal"], compare["shifted"]
    target = shifted + 0.8 * (nominal - shifted)
    rows = []
    for seed in seeds:
        for role in ("human", "learn"):
            report = json.load(open(f"{out}/{role}-s{seed}-eval.json"))
            eps = [e for e in report["episodes"] if e["end"] != "cut" and e["success"] is not None]
            human = [e.get("interventions") or 0 for e in eps]
            rows.append({
                "session": f"{role}-s{seed}",
                "episodes": len(eps),
                "transitions": sum(e["length"] for e in eps),
                "human_steps_first_k": sum(human[:k]),
                "human_steps_after": sum(human[k:]),
                "human_steps_per_episode": human[: k + 2],
                "success_first_k": rate(eps[:k]),
                "success_next": rate(eps[k : k + window]),
                "success_following": rate(eps[k + window : k + 2 * window]),
                "success_last": rate(eps[-window:]),
                "failures": sum(not e["success"] for e in eps),
                "policy_transitions_to_80": to_target(eps, target, window),
            })
    print(f"nominal {nominal:.3f}, shifted {shifted:.3f}, 80 % level {target:.3f}; K = {k}, "
          f"window {window}\n")
    print(f"| session | episodes | human steps in episodes 0…{k - 1} (after) | success 0…{k - 1} "
          f"| next {window} | following {window} | last {window} | policy alone: transitions "
          "to 80 % | failed episodes |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    fmt = lambda x: "–" if x is None else f"{x:.2f}"
    for r in rows:
        print(f"| {r['session']} | {r['episodes']} | {r['human_steps_first_k']} "
              f"({r['human_steps_after']}) | {fmt(r['success_first_k'])} | "
              f"{fmt(r['success_next'])} | {fmt(r['success_following'])} | "
              f"{fmt(r['success_last'])} | {r['policy_transitions_to_80'] or '–'} | "
              f"{r['failures']} |")
    with open(f"{out}/summary.json", "w") as f:
        json.dump({"nominal": nominal, "shifted": shifted, "target": target, "k": k,
                   "window": window, "sessions": rows}, f, indent=2)


if __name__ == "__main__":
    main()
