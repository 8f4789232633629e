"""Zone policies: the actor-critic network, the batched policy bank, the on-disk library and batched PPO."""

from bsel.policies.bank import PolicyBank
from bsel.policies.library import DEFAULT_LIBRARY_DIR, LibraryError, PolicyLibrary, save_run
from bsel.policies.network import ZonePolicy
from bsel.policies.ppo import BatchedPPO, PPOConfig

__all__ = [
    "DEFAULT_LIBRARY_DIR",
    "BatchedPPO",
    "LibraryError",
    "PPOConfig",
    "PolicyBank",
    "PolicyLibrary",
    "ZonePolicy",
    "save_run",
]
