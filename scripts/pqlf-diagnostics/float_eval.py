"""Dev eval of a PQLF network as a float network, 5 or 8 inputs: python scripts/pqlf-diagnostics/float_eval.py DIR [OUT.csv] [WORKERS]
python ceval.py MODELDIR [OUT.csv]"""
import sys, csv, collections
from collections import deque
from multiprocessing import Pool
from pathlib import Path
import numpy as np
sys.path.insert(0, ".")  # run from the repository root
from controller.policies import Policy, PolicyInput
from controller.mlp import DenseReluNetwork
from hil.evaluate import run_controller
from sim_stub.maps import Scenario
from controller.goal import table_class

MODEL = Path(sys.argv[1]) / "models" / "pqlf" / "model.json"
CONFIGS = [(m, n) for m in ("regular", "random", "free") for n in (50, 100, 150)]

class Closing(Policy):
    name = "closing"
    def __init__(self, net, k):
        self.net, self.k = net, k
        self.past = deque(maxlen=k + 1)
    def decide(self, obs: PolicyInput) -> int:
        r = np.clip(np.asarray(obs.ranges_cm, dtype=float), 0, 100)
        x = [*obs.ranges_cm, obs.goal_bearing_rad, obs.goal_distance_m]
        if self.k:
            self.past.append(r)
            x += list(self.past[-1] - self.past[0])
        return int(self.net.predict(np.asarray([x], dtype=float))[0])

def one(args):
    m, n, seed = args
    net = DenseReluNetwork.load(MODEL)
    k = int(net.metadata["config"].get("closing_ticks", 0))
    pol = Closing(net, k)
    run = run_controller(Scenario.generate(m, n, seed), pol, 3000)
    p = run.plant
    ok = p.at_goal() and not p.collided
    cause = "success" if ok else ("static" if p.collisions_static else "moving" if p.collisions_dynamic else "timeout")
    return f"{m}{n}", seed, ok, cause

if __name__ == "__main__":
    jobs = [(m, n, 10000 + k) for m, n in CONFIGS for k in range(30)]
    with Pool(int(sys.argv[3]) if len(sys.argv) > 3 else 2) as pool:
        rows = pool.map(one, jobs, chunksize=4)
    causes = collections.Counter(r[3] for r in rows)
    per = collections.Counter(r[0] for r in rows if r[2])
    print(sys.argv[1], "success", sum(r[2] for r in rows), dict(causes), dict(per), flush=True)
    if len(sys.argv) > 2:
        with open(sys.argv[2], "w") as f:
            csv.writer(f).writerows(rows)
