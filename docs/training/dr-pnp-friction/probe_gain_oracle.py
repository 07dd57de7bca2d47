"""Success of the shipped pick-and-place policy under SPEC with its x, y, z action scaled by C and clipped (ORACLE=1: by C / gain, the episode's own gain undone).

usage: python probe_gain_oracle.py SPEC EPISODES SEED C ORACLE
"""
import sys

import numpy as np

from probe_common import episodes

spec, n, seed, c, oracle = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), sys.argv[5] == "1"


def act(pol, obs, info0):
    a = np.array(pol(obs), dtype=float)
    g = info0["randomization"].get("gain", 1.0)
    a[:3] = np.clip(a[:3] * (c / g if oracle else c), -1, 1)
    return a


S = [bool(infos[-1]["is_success"]) for _, _, infos in episodes("pick-and-place", spec, n, seed, act)]
print(spec, "c", c, "oracle", oracle, np.mean(S))
