"""Success of a policy under --randomize SPEC, split by goal (in the air / on the table), and how often the block was lifted.

usage: python probe_friction.py POLICY SPEC EPISODES SEED   (esdrl eval's episodes)
"""
import sys

import numpy as np

from probe_common import episodes

spec = sys.argv[2]
R = []
for _, traj, infos in episodes(sys.argv[1], spec, int(sys.argv[3]), int(sys.argv[4])):
    air = traj[0]["desired_goal"][2] > 0.43
    maxz = max(o["achieved_goal"][2] for o in traj[1:])
    R.append((air, bool(infos[-1]["is_success"]), maxz > 0.435))
R = np.array(R)
a = R[:,0]; s = R[:,1]; l = R[:,2]
print(spec, f"all {s.mean():.2f} air n={a.sum()} {s[a].mean():.2f} table n={(~a).sum()} {s[~a].mean():.2f} lifted-on-table-goal {l[~a].mean():.2f} lifted-air {l[a].mean():.2f}")
