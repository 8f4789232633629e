"""Numbers stated in the thesis text, and nothing else: what the results document quotes beside its own."""

from __future__ import annotations

__all__ = ["THESIS_RANKING", "THESIS_SEASONALITY_MWH", "THESIS_SOURCE", "THESIS_TRANSFER_MWH"]

#: Section 4.3.3, Figure 4.2: mean Spearman per method and mean Regret@5 where the text gives it.
THESIS_RANKING = {
    "spearman": {"IPW": 0.71, "SNIPW": 0.12, "GK": 0.84, "GN*": 0.65, "SNIP*": 0.66},
    "regret@5": {"GK": 0.19, "SNIP*": 0.05},
}
#: Section 4.3.4, Figures 4.3-4.5: monthly (January) HVAC energy at episode 0 (before retraining), MWh.
THESIS_TRANSFER_MWH = {
    "B_Denver": {"Default": 6.98, "GK-SNIP*": 5.41, "Best GT": 3.99},
    "B_SF": {"Default": 3.96, "GK-SNIP*": 3.31, "Best GT": 2.01},
    "C": {"Default": 4.83, "GK-SNIP*": 4.71, "Best GT": 4.413},
}
#: Section 5.2.4, Figure 5.6: annual energy, mean and standard deviation over the log months, MWh.
THESIS_SEASONALITY_MWH = {
    ("Default", False): (113.21, None),
    ("SimplePolicyTransfer", False): (172.27, 72.64),
    ("PolicyRotation", False): (250.73, 37.24),
    ("NewReward", False): (133.67, 54.60),
    ("PolicyRotation+NewReward", False): (241.86, 53.53),
    ("SimplePolicyTransfer", True): (107.0, 17.63),
    ("PolicyRotation", True): (101.25, 7.55),
    ("NewReward", True): (98.39, 2.43),
    ("PolicyRotation+NewReward", True): (98.82, 9.03),
}
#: The publication the quoted numbers come from.
THESIS_SOURCE = "the thesis *Policy Selection for Transfer Learning in the Building Control Domain*"
