"""Paired success of two policies on the same held-out episodes (esdrl eval's seeds), McNemar exact."""
import sys, json
import gymnasium as gym, numpy as np
from scipy.stats import binomtest
import esdrl  # noqa
from esdrl.rl.pretrained import load_policy_source
from esdrl.rl.seeding import STREAM_EVAL, episode_seed
from esdrl.envs.randomize import DomainRandomization

def outcomes(pol, n, seed, spec):
    env = gym.make(pol.env_id)
    if spec: env = DomainRandomization(env, spec)
    out = np.zeros(n, bool)
    for k in range(n):
        obs, info = env.reset(seed=episode_seed(seed, STREAM_EVAL, k))
        done = False
        while not done:
            obs, _, te, tr, info = env.step(pol(obs)); done = te or tr
        out[k] = bool(info["is_success"])
    return out

a_dir, b_dir, spec, n, seed = sys.argv[1], sys.argv[2], sys.argv[3] or None, int(sys.argv[4]), int(sys.argv[5])
res = {}
A = outcomes(load_policy_source(a_dir), n, seed, spec)
B = outcomes(load_policy_source(b_dir), n, seed, spec)
b10, b01 = int((A & ~B).sum()), int((~A & B).sum())
p = binomtest(b10, b10 + b01, 0.5).pvalue if b10 + b01 else 1.0
print(json.dumps({"a": a_dir, "b": b_dir, "spec": spec, "episodes": n, "seed": seed,
                  "a_success": float(A.mean()), "b_success": float(B.mean()),
                  "a_only": b10, "b_only": b01, "mcnemar_exact_p": p}))
