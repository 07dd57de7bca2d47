"""Success of the shipped pick-and-place policy under SPEC with its x, y, z action scaled by C and clipped (ORACLE=1: by C / gain, the episode's own gain undone).

usage: python probe_gain_oracle.py SPEC EPISODES SEED C ORACLE
"""
import sys, json
import gymnasium as gym, numpy as np
import esdrl  # noqa
from esdrl.rl import load_policy
from esdrl.rl.pretrained import pretrained_dir
from esdrl.rl.seeding import STREAM_EVAL, episode_seed
from esdrl.envs.randomize import DomainRandomization
pol = load_policy(pretrained_dir("pick-and-place"))
spec, n, seed, c, oracle = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), sys.argv[5] == "1"
env = DomainRandomization(gym.make(pol.env_id), spec)
S = []
for k in range(n):
    obs, info = env.reset(seed=episode_seed(seed, STREAM_EVAL, k))
    g = info["randomization"].get("gain", 1.0)
    done = False
    while not done:
        a = np.array(pol(obs), dtype=float)
        a[:3] = np.clip(a[:3] * (c / g if oracle else c), -1, 1)
        obs, _, te, tr, info = env.step(a); done = te or tr
    S.append(bool(info["is_success"]))
print(spec, "c", c, "oracle", oracle, np.mean(S))
