"""Per-episode gain, mass, success, first success step, lift and final distance of POLICY under SPEC, as JSON (OUT).

usage: python probe_gain.py POLICY SPEC EPISODES SEED OUT
"""
import json
import sys

import numpy as np

from probe_common import episodes


def dist(o):
    return float(np.linalg.norm(o["achieved_goal"] - o["desired_goal"]))


rows = []
for info0, traj, infos in episodes(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])):
    first = next((t for t, i in enumerate(infos, 1) if i["is_success"]), None)
    rows.append(dict(g=info0["randomization"].get("gain", 1.0),
                     m=info0["randomization"].get("mass", 1.0), s=bool(infos[-1]["is_success"]),
                     first=first, lifted=any(o["achieved_goal"][2] > 0.44 for o in traj[1:]),
                     d0=dist(traj[0]), dT=dist(traj[-1])))
json.dump(rows, open(sys.argv[5], "w"))
g = np.array([x["g"] for x in rows]); s = np.array([x["s"] for x in rows])
for lo, hi in [(0.1, 0.15), (0.15, 0.2), (0.2, 0.25), (0.25, 0.35), (0.35, 0.5), (0.5, 1.01)]:
    k = (g >= lo) & (g < hi)
    fs = [x["first"] for x, kk in zip(rows, k) if kk and x["first"]]
    print(f"gain {lo}-{hi}: {k.sum()} episodes, success {s[k].mean():.2f}, "
          f"median first success step {np.median(fs) if fs else float('nan')}")
