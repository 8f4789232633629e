"""Zone policies: the actor-critic network, the batched policy bank, the on-disk library and batched PPO."""

from bsel.policies.bank import PolicyBank
from bsel.policies.network import ZonePolicy

__all__ = ["PolicyBank", "ZonePolicy"]
