"""Per-episode gain, mass, success, first success step, lift and final distance of POLICY under SPEC, as JSON (OUT).

usage: python probe_gain.py POLICY SPEC EPISODES SEED OUT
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
rows = []
for k in range(n):
    obs, info = env.reset(seed=episode_seed(seed, STREAM_EVAL, k))
    g = info["randomization"].get("gain", 1.0); m = info["randomization"].get("mass", 1.0)
    first = None; t = 0; done = False; lifted = False
    d0 = float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]))
    while not done:
        obs, _, te, tr, info = env.step(pol(obs)); done = te or tr; t += 1
        if info["is_success"] and first is None: first = t
        if obs["achieved_goal"][2] > 0.44: lifted = True
    rows.append(dict(g=g, m=m, s=bool(info["is_success"]), first=first, lifted=lifted, d0=d0,
                     dT=float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]))))
json.dump(rows, open(sys.argv[5], "w"))
g = np.array([x["g"] for x in rows]); s = np.array([x["s"] for x in rows])
for lo, hi in [(0.1, 0.15), (0.15, 0.2), (0.2, 0.25), (0.25, 0.35), (0.35, 0.5), (0.5, 1.01)]:
    k = (g >= lo) & (g < hi)
    fs = [x["first"] for x, kk in zip(rows, k) if kk and x["first"]]
    print(f"gain {lo}-{hi}: {k.sum()} episodes, success {s[k].mean():.2f}, "
          f"median first success step {np.median(fs) if fs else float('nan')}")
