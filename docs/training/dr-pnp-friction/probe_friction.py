"""Success of a policy under --randomize SPEC, split by goal (in the air / on the table), and how often the block was lifted.

usage: python probe_friction.py POLICY SPEC EPISODES SEED   (esdrl eval's episodes)
"""
import sys, json
import gymnasium as gym, numpy as np
import esdrl  # noqa
from esdrl.rl import load_policy
from esdrl.rl.pretrained import pretrained_dir
from esdrl.rl.seeding import STREAM_EVAL, episode_seed
from esdrl.envs.randomize import DomainRandomization
pol = load_policy(sys.argv[1] if "/" in sys.argv[1] else pretrained_dir(sys.argv[1]))
spec, n, seed = sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
env = DomainRandomization(gym.make(pol.env_id), spec)
R = []
for k in range(n):
    obs, info = env.reset(seed=episode_seed(seed, STREAM_EVAL, k))
    air = obs["desired_goal"][2] > 0.43
    done = False; maxz = 0
    while not done:
        obs, _, te, tr, info = env.step(pol(obs)); done = te or tr
        maxz = max(maxz, obs["achieved_goal"][2])
    R.append((air, bool(info["is_success"]), maxz > 0.435))
R = np.array(R)
a = R[:,0]; s = R[:,1]; l = R[:,2]
print(spec, f"all {s.mean():.2f} air n={a.sum()} {s[a].mean():.2f} table n={(~a).sum()} {s[~a].mean():.2f} lifted-on-table-goal {l[~a].mean():.2f} lifted-air {l[a].mean():.2f}")
