import sys, numpy as np
sys.path.insert(0, ".")  # run from the repository root
from controller.mlp import DenseReluNetwork
for d in sys.argv[1:]:
    net = DenseReluNetwork.load(f"{d}/models/pqlf/model.json")
    row = []
    for side in (4, 6, 8, 10, 12, 15, 18):
        x = np.array([[side, 100, 100, b, 3.0] for b in (-1.0, 0.0, 1.0)] + [[100, 100, side, b, 3.0] for b in (-1.0, 0.0, 1.0)], float)
        row.append(f"{side}:" + "".join(str(c) for c in net.predict(x)))
    print(d, " ".join(row))
