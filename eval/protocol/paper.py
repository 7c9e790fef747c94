"""The paper's reported numbers (Tables 3-6 of the Sensors 2022 article), to print beside ours."""

from __future__ import annotations

# Table 3: the proposed agent on the source task (success %, return mean, return std).
SOURCE = {
    "pendulum": {
        "proposed": (100, -146.51, 85.24),
        "ppo": (100, -134.77, 93.59),
        "nfqi": (100, -189.01, 87.09),
    },
    "window-open": {
        "proposed": (94, 1586.38, 229.00),
        "ppo": (97, 1827.56, 410.98),
        "nfqi": (76, 752.00, 476.77),
    },
    "door": {
        "proposed": (87, 2250.04, 1428.60),
        "ppo": (91, 2450.42, 1303.48),
        "nfqi": (65, 1252.55, 1213.15),
    },
}
# Table 4: the target task after adaptation.
TARGET = {
    "cartpole": {
        "proposed": (100, 500.00, 0.0),
        "proposed_finetune": (77, 433.44, 86.52),
        "ppo_finetune": (87, 487.63, 32.74),
        "nfqi_tatl": (80, 476.63, 61.84),
    },
    "window-close": {
        "proposed": (83, 2340.59, 642.69),
        "proposed_finetune": (72, 1513.07, 566.09),
        "ppo_finetune": (80, 2215.98, 608.33),
        "nfqi_tatl": (63, 1447.53, 641.16),
    },
    "hammer": {
        "proposed": (82, 13137.42, 2709.57),
        "proposed_finetune": (50, 1741.76, 1035.17),
        "ppo_finetune": (77, 3022.64, 1115.92),
        "nfqi_tatl": (67, 2591.46, 1231.70),
    },
}
# Table 5: loss of source success after adaptation, in points.
DETERIORATION = {
    "pendulum": {"proposed": 18, "proposed_finetune": 41, "ppo_finetune": 32, "nfqi_tatl": 24},
    "window-open": {"proposed": 32, "proposed_finetune": 73, "ppo_finetune": 58, "nfqi_tatl": 62},
    "door": {"proposed": 44, "proposed_finetune": 74, "ppo_finetune": 83, "nfqi_tatl": 51},
}
# Table 6: training time of adaptation, seconds per epoch (GTX 1080 Ti + i7-8750H).
EPOCH_SECONDS = {
    "pendulum-cartpole": {"proposed": 87.051, "proposed_finetune": 74.680, "ppo_finetune": 86.801},
    "window": {"proposed": 163.768, "proposed_finetune": 114.290, "ppo_finetune": 184.472},
    "door-hammer": {"proposed": 503.19, "proposed_finetune": 321.87, "ppo_finetune": 557.416},
}
PAPER_LABELS = {
    "proposed": "Proposed agent + proposed adaptation",
    "proposed_finetune": "Proposed agent + fine-tuning",
    "ppo_finetune": "PPO + fine-tuning",
    "nfqi_tatl": "NFQI + TA-TL",
    "ppo": "PPO",
    "nfqi": "NFQI",
}
