"""The paper's reported numbers, in one place (Zain & Shalaby, "Real-Time Obstacle Avoidance for a
Mobile Robot Using CNN-Based Sensor Fusion", NILES 2025).

They come from the authors' private real-robot dataset, so our simulated numbers are not expected
to equal them: the report and `fusionnav evaluate --paper` put them side by side as anchors.
"""

from __future__ import annotations

NETEMB_PARAMETERS = 21_040_049  # trainable parameters of NetEmb at 90x160 input

LR_GRID = (1e-6, 3e-6, 3e-5, 1e-4, 3e-4)  # the initial learning rates of the grid search (Table 1)

TABLE1 = {  # training loss (MSE) after 5 epochs at each initial learning rate
    "netemb": {1e-6: 0.004212, 3e-6: 0.003807, 3e-5: 0.002483, 1e-4: 0.002042, 3e-4: 0.002245},
    "netconemb": {1e-6: 0.004170, 3e-6: 0.004128, 3e-5: 0.001919, 1e-4: 0.001897, 3e-4: 0.001543},
    "netgated": {1e-6: 0.004328, 3e-6: 0.004327, 3e-5: 0.002787, 1e-4: 0.004444, 3e-4: 0.004257},
}

TABLE2 = {  # MAE, RMSE, MedAE (x10^3 rad/s), VS on the authors' real-robot test set
    "netemb": (6.58, 21.68, 1.19, 0.94),
    "netconemb": (6.04, 21.42, 0.58, 0.94),
    "netgated": (9.51, 22.88, 3.49, 0.93),
}

TABLE3 = {  # the same, each net retrained on one modality
    ("netemb", "color"): (6.05, 18.76, 1.60, 0.96),
    ("netemb", "depth"): (9.38, 28.94, 1.89, 0.90),
    ("netconemb", "color"): (4.81, 19.90, 0.32, 0.95),
    ("netconemb", "depth"): (9.71, 32.18, 0.98, 0.87),
    ("netgated", "color"): (6.47, 20.90, 1.36, 0.95),
    ("netgated", "depth"): (10.38, 30.61, 2.20, 0.89),
}

# Real-robot closed loop (3 trials per environment per net); sensor-failure trials are pooled over both.
SUCCESS = {
    ("netemb", "fused"): {"known": "3/3", "unknown": "0/3", "pooled": "3/6"},
    ("netconemb", "fused"): {"known": "3/3", "unknown": "3/3", "pooled": "6/6"},
    ("netgated", "fused"): {"known": "3/3", "unknown": "0/3", "pooled": "3/6"},
    ("netemb", "color"): {"pooled": "0/6"},
    ("netconemb", "color"): {"pooled": "0/6"},
    ("netgated", "color"): {"pooled": "3/6"},
    ("netemb", "depth"): {"pooled": "6/6"},
    ("netconemb", "depth"): {"pooled": "6/6"},
    ("netgated", "depth"): {"pooled": "5/6"},
}
