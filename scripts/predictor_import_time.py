"""What a fresh process pays before its first layout prediction (issue 34): import, load, predict one panorama.

Imports numpy and torch, then the layout predictor, loads the shipped ``layout_sp.safetensors``
(``LayoutPredictor()``) and predicts one random 512 x 1024 panorama on the CPU, timing each phase with
``time.perf_counter``; with ``--adamw`` it then builds ``torch.optim.AdamW`` over the network's parameters,
as ``adapt`` does before fine-tuning (any torch optimiser imports ``torch._dynamo`` the first time).
Prints one JSON line, with whether ``pytorch_lightning`` and ``torch._dynamo`` were imported.

    PYTHONPATH=<checkout> python scripts/predictor_import_time.py [--adamw]
    PYTHONPATH=<checkout> python -X importtime scripts/predictor_import_time.py 2> imports.txt

Run it from outside the checkout (``cd /tmp``) with ``PYTHONPATH`` naming the code to time, so that two
checkouts compare side by side (docs/benchmarks.md, "Inference without Lightning").
"""

import json
import sys
import time

t0 = time.perf_counter()
import numpy as np  # noqa: E402
import torch  # noqa: E402

t1 = time.perf_counter()
from layoutmvs.systems.layout_predict import LayoutPredictor  # noqa: E402

predictor = LayoutPredictor()
t2 = time.perf_counter()
image = np.random.default_rng(0).integers(0, 256, (512, 1024, 3), dtype=np.uint8)
layout, room_height = predictor(image)
t3 = time.perf_counter()
figures = {
    "import_numpy_torch_s": round(t1 - t0, 3),
    "import_predictor_and_load_s": round(t2 - t1, 3),
    "first_prediction_s": round(t3 - t2, 3),
    "total_s": round(t3 - t0, 3),
}
if "--adamw" in sys.argv[1:]:
    torch.optim.AdamW([p for p in predictor.model.parameters() if p.requires_grad], lr=1e-4)
    figures["adamw_s"] = round(time.perf_counter() - t3, 3)
    figures["total_s"] = round(time.perf_counter() - t0, 3)
figures |= {
    "pytorch_lightning_imported": "pytorch_lightning" in sys.modules,
    "torch_dynamo_imported": "torch._dynamo" in sys.modules,
    "corners": len(layout.corners),
    "room_height_m": room_height,
}
print(json.dumps(figures))
