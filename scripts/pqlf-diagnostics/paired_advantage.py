"""Paired Monte Carlo advantage of drive-on vs the table's turn at one-side-blocked states (training scenarios),
under the hand rule afterwards. python adv.py HOLD NSTATES"""
import sys, copy
sys.path.insert(0, ".")  # run from the repository root
import numpy as np
from controller.goal import table_class
from training.pqlf import executed
from training.qlearning import episode_seed
from training.rl_common import episode_options, make_env
HOLD = int(sys.argv[1]); NS = int(sys.argv[2]); LO = 8.0
def hand(obs):
    t = table_class(float(obs[0]), float(obs[1]), float(obs[2]), 20.0)
    if t in (4, 5) and (obs[0] if t == 4 else obs[2]) >= LO:
        return 2
    return t
def rollout(env, obs, first, hold):
    g = {0.99: 0.0, 1.0: 0.0}; k = 0
    t0 = table_class(float(obs[0]), float(obs[1]), float(obs[2]), 20.0)
    while True:
        t = table_class(float(obs[0]), float(obs[1]), float(obs[2]), 20.0)
        c = first if (k < hold and t == t0) else hand(obs)
        obs, r, term, trunc, info = env.step(executed(obs.astype(float), c, 20.0))
        for gm in g: g[gm] += gm ** k * float(r)
        k += 1
        if term or trunc: return g, info["is_success"], info["collision"]
env = make_env(1000)
rng = np.random.default_rng(1)
rows = []
ep = 0
while len(rows) < NS:
    obs, info = env.reset(seed=episode_seed(7, ep), options=episode_options(ep, "")); ep += 1
    while True:
        t = table_class(float(obs[0]), float(obs[1]), float(obs[2]), 20.0)
        if t in (4, 5) and rng.random() < 0.05 and len(rows) < NS:
            side = float(obs[0] if t == 4 else obs[2])
            res = {}
            for c in (2, t):
                e = copy.deepcopy(env)
                res[c] = rollout(e, obs.copy(), c, HOLD)
            rows.append((side, res[2][0][0.99] - res[t][0][0.99], res[2][0][1.0] - res[t][0][1.0], res[2][1] - res[t][1], res[2][2] - res[t][2]))
        obs, r, term, trunc, info = env.step(executed(obs.astype(float), hand(obs), 20.0))
        if term or trunc: break
a = np.array(rows)
for lo, hi in ((0, 6), (6, 8), (8, 10), (10, 13), (13, 16), (16, 20)):
    m = (a[:, 0] >= lo) & (a[:, 0] < hi)
    if m.sum():
        s = a[m]
        print(f"side [{lo},{hi}) n {m.sum():3d}  adv γ.99 {s[:,1].mean():+.4f} ± {s[:,1].std()/np.sqrt(len(s)):.4f}  "
              f"γ1 {s[:,2].mean():+.3f} ± {s[:,2].std()/np.sqrt(len(s)):.3f}  Δsuccess {s[:,3].mean():+.3f}  Δcollision {s[:,4].mean():+.3f}")
