"""Train a PQLF variant into build/dev/NAME/models: python scripts/pqlf-diagnostics/train_variant.py NAME seed episodes key=value ... (env RANGE_HIGH, K1, K2)"""
import sys, json, time
from pathlib import Path
from dataclasses import replace
sys.path.insert(0, ".")  # run from the repository root
from controller.mlp import DenseReluNetwork
from training import pqlf
import os, math
if os.environ.get("RANGE_HIGH"):
    h = float(os.environ["RANGE_HIGH"]); pqlf.INPUT_HIGH = (h, h, h, math.pi, 30.0)
if os.environ.get("K1") or os.environ.get("K2"):
    from sim_stub.env import NavEnv, RewardConfig
    from training.rl_common import ClassActions
    _rc = RewardConfig(k1=float(os.environ.get("K1", "-0.01")), k2=float(os.environ.get("K2", "-1.0")))
    print("reward", _rc)
    pqlf.make_env = lambda m: ClassActions(NavEnv(max_steps=m, reward=_rc))
name, seed, episodes = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
over = {}
for kv in sys.argv[4:]:
    k, v = kv.split("=")
    f = pqlf.PqlfConfig.__dataclass_fields__[k]
    over[k] = type(getattr(pqlf.PqlfConfig(), k))(v) if not isinstance(getattr(pqlf.PqlfConfig(), k), bool) else v == "1"
root = Path("build/dev") / name
out = root / "models" / "pqlf"; out.mkdir(parents=True, exist_ok=True)
perc = Path(os.environ.get("PERCEPTRON", "build/paper/models/perceptron/model.json"))
cfg = replace(pqlf.PqlfConfig(), episodes=episodes, **over)
t = time.time()
st = pqlf.train(cfg, seed, DenseReluNetwork.load(perc))
net = pqlf.to_network(st.params, st.prior, cfg, seed, st.episodes_done)
net.save(out / "model.json")
import shutil
(root / "models" / "perceptron").mkdir(exist_ok=True)
shutil.copy(perc, root / "models" / "perceptron" / "model.json")
last = st.history[-100:]
print(name, "train s", round(time.time() - t), "last100 success", sum(r.success for r in last))
