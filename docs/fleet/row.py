"""One row of docs/fleet/run.sh's fleet.csv: OUT K SECONDS CHECKPOINT.

From the learner's exit summary (its line in OUT/fleet-K.log) and `egtqc bag adaptation` over
the K robots' bags (OUT/compare-K.json): transitions stored and updates run by the learner in
the session (the checkpoint's own updates taken off), per second of the session, the updates
it owed but skipped (backlog cap), the recovered fraction averaged over the robots, and the
transitions each robot took until its moving success mean reached 80 % of the loss back, with
the fleet's transitions and the wall time that makes (each robot steps at the task's rate).
"""

import json
import sys

out, k, secs, ckpt = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
line = next(l for l in open(f"{out}/fleet-{k}.log") if '"node":"egtqc_learner"' in l)
s = json.loads(line[line.index("{"):])
start = json.load(open(f"{ckpt}/meta.json"))["updates"]
stored = sum(r["stored"] for r in s["robots"].values())
updates = s["updates"] - start
cmp = json.load(open(f"{out}/compare-{k}.json"))
adapted = [x for x in cmp["sessions"] if x["role"] == "adapted"]
recovered = sum(x["recovered"] for x in adapted) / len(adapted)
t80 = [x.get("transitions_to_target") for x in adapted]
reached = [t for t in t80 if t is not None]
per_robot = "/".join("-" if t is None else str(t) for t in t80)
fleet = sum(reached) if len(reached) == len(t80) else ""
# fetch:reach steps every 0.04 s in real time; the robots learn side by side.
wall = f"{max(reached) * 0.04:.0f}" if len(reached) == len(t80) else ""
print(
    f"{k},{secs:.0f},{stored},{updates},{s['skipped_updates']},{stored / secs:.1f},"
    f"{updates / secs:.1f},{updates / max(stored, 1):.2f},{recovered:.3f},{per_robot},"
    f"{fleet},{wall},{s['versions_published']}"
)
