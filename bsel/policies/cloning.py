"""Behaviour cloning: policies fitted to the building's own logs (the WS-MA and WS-SA warm starts).

The thesis compares its transfer with policies warm-started from the same two weeks of logs the selection used:
the logged minimum fractions (what the building's own controller set) are imitated by supervised learning, then
trained on with PPO. This module does the imitation for both agent layouts:

- :func:`clone_zone_policies`: the per-zone agents of :class:`~bsel.policies.ppo.BatchedPPO` (WS-MA), each
  zone's actor fitted to that zone's logged actions;
- :func:`clone_joint_policy`: one agent for all zones (:class:`~bsel.policies.joint.JointAgent`, WS-SA), its
  actor fitted to the joint logged actions.

Both set the observation statistics from all logged states first (what the normalisation would have seen), then
minimise the mean squared error between the deterministic action (the actor mean through its action map,
fraction of the maximum flow) and the logged action over the steps in which the zone's air loop ran (an action has
no effect while it is off). The fit is full-batch Adam, deterministic for a seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from bsel.logs.loader import LogTable
from bsel.spaces import ACTION_HIGH, ACTION_LOW, STATE_NAMES, squash, to_action

__all__ = ["CloneFit", "LoggedSteps", "clone_joint_policy", "clone_zone_policies", "logged_steps"]

#: Full-batch Adam steps and step size of the fit.
CLONE_EPOCHS = 300
CLONE_LEARNING_RATE = 3e-3
#: A cloned action within this many fraction points of the logged one counts as reproduced.
CLONE_TOLERANCE = 0.05


@dataclass(frozen=True)
class LoggedSteps:
    """The logs as aligned arrays over the steps every zone has.

    Attributes
    ----------
    zones : the Z zones, in the order of the arrays.
    states : ``[T, Z, 6]`` states (bsel.spaces order).
    actions : ``[T, Z]`` logged minimum fractions.
    active : ``[T, Z]`` whether the zone's air loop ran in the step (the steps the fit uses).
    """

    zones: tuple[str, ...]
    states: np.ndarray
    actions: np.ndarray
    active: np.ndarray


@dataclass(frozen=True)
class CloneFit:
    """How well the cloned policies reproduce the logged actions (on the logs they were fitted to).

    Attributes
    ----------
    n_steps : logged steps with the air loop on, summed over zones.
    mae : mean absolute error of the cloned deterministic action (fraction of the maximum flow).
    within_tolerance : share of those steps whose cloned action is within :data:`CLONE_TOLERANCE` of the log.
    zone_mae : per zone, the mean absolute error.
    """

    n_steps: int
    mae: float
    within_tolerance: float
    zone_mae: dict[str, float]

    def to_dict(self) -> dict:
        return {
            "n_steps": self.n_steps,
            "mae": self.mae,
            "within_tolerance": self.within_tolerance,
            "tolerance": CLONE_TOLERANCE,
            "zone_mae": dict(self.zone_mae),
        }


def logged_steps(table: LogTable, zones: Sequence[str]) -> LoggedSteps:
    """Align the logs of ``zones`` on their common timestamps.

    Raises
    ------
    ValueError
        naming the zones the logs lack, or when the zones share no timestamp.
    """
    frame = table.frame
    missing = [z for z in zones if z not in set(frame["zone"])]
    if missing:
        raise ValueError(f"the logs {table.source} have no rows for zone(s) {', '.join(missing)}")
    frame = frame[frame["zone"].isin(list(zones))]
    counts = frame.groupby("timestamp")["zone"].nunique()
    common = counts.index[counts.to_numpy() == len(zones)]
    if len(common) == 0:
        raise ValueError(f"the logs {table.source} have no timestamp at which every zone is logged")
    frame = frame[frame["timestamp"].isin(common)].set_index(["timestamp", "zone"]).sort_index()
    index = pd.MultiIndex.from_product([common.sort_values(), list(zones)], names=["timestamp", "zone"])
    frame = frame.reindex(index)
    t, z = len(common), len(zones)
    states = frame[list(STATE_NAMES)].to_numpy(dtype=np.float64).reshape(t, z, len(STATE_NAMES))
    actions = frame["action"].to_numpy(dtype=np.float64).reshape(t, z)
    active = (frame["hvac_on"].to_numpy(dtype=np.int64) == 1).reshape(t, z)
    active &= (actions >= ACTION_LOW - 1e-9) & (actions <= ACTION_HIGH + 1e-9)
    if not active.any():
        raise ValueError(f"the logs {table.source} have no step with the air loop on: nothing to imitate")
    return LoggedSteps(tuple(zones), states, np.clip(actions, ACTION_LOW, ACTION_HIGH), active)


def _fit(params, mean_of, targets, mask, epochs: int, learning_rate: float, action_of=squash) -> None:
    """Full-batch Adam on ``params`` minimising the masked MSE of ``action_of(mean_of())`` against ``targets``
    (``action_of``: the action map, :func:`bsel.spaces.squash` by default)."""
    import torch

    optimizer = torch.optim.Adam(params, lr=learning_rate)
    weight = mask / mask.sum()
    for _ in range(epochs):
        optimizer.zero_grad()
        loss = (weight * (action_of(mean_of()) - targets) ** 2).sum()
        loss.backward()
        optimizer.step()


def _fit_report(zones: Sequence[str], predicted: np.ndarray, logs: LoggedSteps) -> CloneFit:
    err = np.abs(predicted - logs.actions)
    on = logs.active
    zone_mae = {z: float(err[on[:, i], i].mean()) if on[:, i].any() else float("nan") for i, z in enumerate(zones)}
    return CloneFit(
        n_steps=int(on.sum()),
        mae=float(err[on].mean()),
        within_tolerance=float((err[on] <= CLONE_TOLERANCE).mean()),
        zone_mae=zone_mae,
    )


def clone_zone_policies(
    agent, logs: LoggedSteps, *, epochs: int = CLONE_EPOCHS, learning_rate: float = CLONE_LEARNING_RATE
) -> CloneFit:
    """Fit the actors of a :class:`~bsel.policies.ppo.BatchedPPO` to the logged actions of ``logs.zones`` (in
    place; each a zone of ``agent.zone_names``; the agent's other zones are left as they are).

    Those zones' observation statistics become those of their logged states; critics and log-std are left as
    they are (the critic learns in the first PPO updates).
    """
    import torch

    from bsel.policies.network import normalize_obs, stacked_mlp

    unknown = [z for z in logs.zones if z not in agent.zone_names]
    if unknown:
        raise ValueError(f"zones {', '.join(unknown)} are not zones of the agent")
    rows = [agent.zone_names.index(z) for z in logs.zones]
    t = len(logs.states)
    states = np.zeros((agent.n_zones, t, logs.states.shape[2]))
    states[rows] = logs.states.transpose(1, 0, 2)
    targets_np = np.full((agent.n_zones, t), 0.5)
    targets_np[rows] = logs.actions.T
    mask_np = np.zeros((agent.n_zones, t))
    mask_np[rows] = logs.active.T
    # every logged step (as training would see it), per zone
    agent.obs_rms.mean[rows] = states[rows].mean(axis=1)
    agent.obs_rms.var[rows] = states[rows].var(axis=1)
    agent.obs_rms.count = float(t)
    obs = normalize_obs(
        torch.as_tensor(states, dtype=torch.float32),
        torch.as_tensor(agent.obs_rms.mean[:, None, :], dtype=torch.float32),
        torch.as_tensor(agent.obs_rms.var[:, None, :], dtype=torch.float32),
    )
    layers = agent._layers("actor")
    params = [p for pair in layers for p in pair]
    targets = torch.as_tensor(targets_np, dtype=torch.float32)
    mask = torch.as_tensor(mask_np, dtype=torch.float32)
    _fit(
        params,
        lambda: stacked_mlp(obs, layers)[..., 0],
        targets,
        mask,
        epochs,
        learning_rate,
        action_of=lambda x: to_action(x, agent.zone_flags),  # each zone's action map
    )
    agent.optimizer.state.clear()  # the PPO optimiser starts afresh from the cloned weights
    agent._refresh_inference()
    predicted = np.stack([agent.predict(states[:, k], deterministic=True) for k in range(t)])[:, rows]
    return _fit_report(logs.zones, predicted, logs)


def clone_joint_policy(
    agent, logs: LoggedSteps, *, epochs: int = CLONE_EPOCHS, learning_rate: float = CLONE_LEARNING_RATE
) -> CloneFit:
    """Fit the actor of a :class:`~bsel.policies.joint.JointAgent` to the joint logged actions (in place)."""
    import torch

    if tuple(agent.zones) != tuple(logs.zones):
        raise ValueError("the agent's zones and the logs' zones differ")
    flat = logs.states.reshape(len(logs.states), -1)  # [T, Z*6]
    agent.set_obs_stats(flat.mean(axis=0), flat.var(axis=0), float(len(flat)))
    obs = torch.as_tensor(agent.normalize(flat), dtype=torch.float32)
    policy = agent.model.policy
    params = list(policy.mlp_extractor.policy_net.parameters()) + list(policy.action_net.parameters())

    def mean_of():
        latent_pi, _ = policy.mlp_extractor(policy.extract_features(obs))
        return policy.action_net(latent_pi)

    targets = torch.as_tensor(logs.actions, dtype=torch.float32)
    mask = torch.as_tensor(logs.active, dtype=torch.float32)
    _fit(params, mean_of, targets, mask, epochs, learning_rate)
    policy.optimizer.state.clear()
    full = np.stack([agent.predict(flat[t], deterministic=True) for t in range(len(flat))])
    return _fit_report(logs.zones, full, logs)
