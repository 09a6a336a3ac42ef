"""Dev eval of a hand rule: drive on along a side blocked at LO..19 cm; in a corridor narrower than C cm per side... 
python hand.py LO [CORR_MIN]"""
import sys, collections
from multiprocessing import Pool
sys.path.insert(0, ".")  # run from the repository root
from controller.policies import Policy, PolicyInput
from controller.goal import table_class
from hil.evaluate import run_controller
from sim_stub.maps import Scenario
LO = float(sys.argv[1]); CMIN = float(sys.argv[2]) if len(sys.argv) > 2 else 0.0
CONFIGS = [(m, n) for m in ("regular", "random", "free") for n in (50, 100, 150)]
class Hand(Policy):
    name = "hand"
    def decide(self, obs: PolicyInput) -> int:
        l, f, r = obs.ranges_cm
        t = table_class(l, f, r, 20.0)
        if t in (4, 5):
            side = l if t == 4 else r
            if side >= LO:
                return 2  # drive on along it
        if t == 2 and CMIN and min(l, r) < CMIN:
            return 4 if l < r else 5  # turn away from the nearer wall
        return t
def one(args):
    m, n, seed = args
    run = run_controller(Scenario.generate(m, n, seed), Hand(), 3000)
    p = run.plant
    ok = p.at_goal() and not p.collided
    return f"{m}{n}", seed, ok, ("success" if ok else "static" if p.collisions_static else "moving" if p.collisions_dynamic else "timeout")
if __name__ == "__main__":
    jobs = [(m, n, 10000 + k) for m, n in CONFIGS for k in range(30)]
    with Pool(1) as pool:
        rows = pool.map(one, jobs, chunksize=4)
    print(sys.argv[1:], "success", sum(r[2] for r in rows), dict(collections.Counter(r[3] for r in rows)), flush=True)
