"""Does PPO learn the trivial optimum of one zone? bsel's batched PPO against stable-baselines3's PPO.

A diagnostic of the library's training, apart from its multi-agent credit problem: one zone of a building is
controlled (every other zone follows the building's own controller) and rewarded with minus its own reheat per
step (kWh), the thesis reward. For that reward the lowest minimum fraction (0.1) is the optimum of every state, so
a learner that works must approach it. Both learners get the same budget (episodes of the same period), the same
hyperparameters (:class:`bsel.policies.ppo.PPOConfig` defaults: 1 024 steps per update, minibatches of 256,
5 epochs, learning rate 3e-4, gamma 0.99, initial log-std -0.5, tanh MLPs of 64 x 64) and the same initial mean
action (0.3, the default controller's):

- ``bsel``: :class:`~bsel.policies.ppo.BatchedPPO` with one zone, driven from the runner's callback (actions
  squashed into [0.1, 1] by the sigmoid map);
- ``bsel-clip``: the same learner with the ``clip`` action map (:mod:`bsel.spaces`): its Gaussian on the box
  rescaled to [-1, 1] and clipped there, SB3's parameterisation, so that the two differ in their code only;
- ``sb3``: stable-baselines3's ``PPO("MlpPolicy")`` on :class:`bsel.sim.env.SingleZoneEnv` with ``VecNormalize``
  observations and the action rescaled to [-1, 1] (SB3's recommended practice; its Gaussian is clipped to the
  box).

Reported per learner: the return of every training episode (the learning curve), and the deterministic final
policy's reheat and mean action over the period, next to the same zone at the default controller and at a fixed
0.1 (both simulated).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

__all__ = ["PPOCheck", "single_zone_check"]

#: Fraction of the maximum flow both learners start from (the bundled models' own minimum).
INIT_ACTION = 0.3


@dataclass
class PPOCheck:
    """Outcome of :func:`single_zone_check`.

    Attributes
    ----------
    building, zone, start, days, episodes : the setting.
    references : ``controller -> {"reheat_kwh", "mean_action"}`` for ``default`` and ``fixed 0.1`` (the zone's
        reheat over the period, kWh, and its mean minimum fraction over the steps its air loop ran).
    learners : ``learner -> {"reheat_kwh", "mean_action", "wall_s"}`` of the final deterministic policy.
    curves : one row per learner and training episode: ``learner, episode, return`` (minus the zone's reheat of
        the stochastic training episode, kWh).
    """

    building: str
    zone: str
    start: str
    days: int
    episodes: int
    references: dict[str, dict[str, float]] = field(default_factory=dict)
    learners: dict[str, dict[str, float]] = field(default_factory=dict)
    curves: pd.DataFrame | None = None

    def table(self) -> pd.DataFrame:
        rows = [{"controller": k, **v} for k, v in {**self.references, **self.learners}.items()]
        return pd.DataFrame(rows)


def _zone_result(result, zone: str) -> dict[str, float]:
    rec = result.records[result.records["zone"] == zone]
    on = rec[rec["hvac_on"] == 1] if "hvac_on" in rec else rec
    return {"reheat_kwh": float(rec["reheat_kwh"].sum()), "mean_action": float(on["action"].mean())}


def _run_bsel(
    runner, zone_index: int, episodes: int, seed: int, log_std_init: float, action_map: str = "sigmoid"
) -> tuple[list[float], object]:
    from bsel.objective import get_objective
    from bsel.policies.ppo import BatchedPPO, PPOConfig
    from bsel.policies.train import last_step_rewards

    agent = BatchedPPO(1, PPOConfig(seed=seed, log_std_init=log_std_init, action_map=action_map))
    agent.start_at(INIT_ACTION)

    def controller(states, info):
        if info.step > 0:
            agent.observe(-info.reheat_kwh[zone_index : zone_index + 1], done=False)
        actions = np.asarray(info.default_action, dtype=float).copy()
        actions[zone_index] = agent.act(states[zone_index : zone_index + 1])[0]
        return actions

    for _ in range(episodes):
        result = runner.run(controller)
        last = last_step_rewards(get_objective("heating"), result.records, runner.zones)
        agent.observe(last[zone_index : zone_index + 1], done=True)
    returns = [float(r[0]) for r in agent.episode_returns]

    def deterministic(states, info):
        actions = np.asarray(info.default_action, dtype=float).copy()
        actions[zone_index] = agent.predict(states[zone_index : zone_index + 1], deterministic=True)[0]
        return actions

    return returns, runner.run(deterministic)


def _run_sb3(spec, zone: str, options, episodes: int, seed: int, log_std_init: float) -> tuple[list[float], object]:
    import dataclasses

    import torch
    from gymnasium.wrappers import RescaleAction
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from bsel.policies.joint import sb3_ppo
    from bsel.policies.ppo import PPOConfig
    from bsel.policies.train import ppo_settings
    from bsel.sim.env import SingleZoneEnv
    from bsel.spaces import ACTION_HIGH, ACTION_LOW

    cfg = dataclasses.replace(PPOConfig(), log_std_init=log_std_init)
    env = SingleZoneEnv(spec, zone, options, reward="heating")
    monitor = Monitor(RescaleAction(env, -1.0, 1.0))
    venv = VecNormalize(DummyVecEnv([lambda: monitor]), norm_obs=True, norm_reward=False, gamma=cfg.gamma)
    model = sb3_ppo(venv, ppo_settings(cfg), seed=seed)
    with torch.no_grad():
        model.policy.action_net.bias.fill_(-1.0 + 2.0 * (INIT_ACTION - ACTION_LOW) / (ACTION_HIGH - ACTION_LOW))
    steps = env.runner.patched.n_steps
    model.learn(total_timesteps=episodes * steps)
    returns = [float(r) for r in monitor.get_episode_rewards()][:episodes]
    # the deterministic final policy over one more episode (statistics frozen)
    venv.training = False
    obs = venv.reset()
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, dones, _ = venv.step(action)
        done = bool(dones[0])
    result = env.last_result
    env.close()
    return returns, result


#: The learners compared, and the action map of bsel's (``sb3`` is stable-baselines3's PPO).
LEARNERS = ("bsel", "bsel-clip", "sb3")
_BSEL_ACTION_MAPS = {"bsel": "sigmoid", "bsel-clip": "clip"}


def single_zone_check(
    spec,
    zone: str,
    start: str = "01-02",
    days: int = 7,
    episodes: int = 40,
    seed: int = 0,
    *,
    learners: tuple[str, ...] = LEARNERS,
    log_std_init: float | None = None,
) -> PPOCheck:
    """Run the diagnostic (see the module docstring); about ``episodes + 1`` simulations of the period per
    learner. ``log_std_init`` replaces the initial log-std of all (default: :class:`PPOConfig`'s, -0.5; ``bsel``'s
    is in the pre-squash space, ``bsel-clip``'s and SB3's in the rescaled [-1, 1] action space)."""
    from bsel.policies.ppo import PPOConfig

    unknown = [x for x in learners if x not in LEARNERS]
    if unknown:
        raise ValueError(f"unknown learner(s) {', '.join(unknown)}; expected {', '.join(LEARNERS)}")
    log_std = PPOConfig().log_std_init if log_std_init is None else float(log_std_init)
    from bsel.sim import PatchOptions, build_runner

    # a check of the library's learners on the source building: the whole action range, as in library training
    options = PatchOptions(start=start, days=days, ventilation_floor=False)
    runner = build_runner(spec, options)
    if zone not in runner.zones:
        raise ValueError(f"{zone!r} is not a VAV zone of {spec.key}; zones: {', '.join(runner.zones)}")
    zi = runner.zones.index(zone)
    check = PPOCheck(spec.key, zone, start, days, episodes)
    check.references["default"] = _zone_result(runner.run(None), zone)

    def fixed(_states, info):
        actions = np.asarray(info.default_action, dtype=float).copy()
        actions[zi] = 0.1
        return actions

    check.references["fixed 0.1"] = _zone_result(runner.run(fixed), zone)
    rows = []
    for name in learners:
        t0 = time.perf_counter()
        if name in _BSEL_ACTION_MAPS:
            returns, final = _run_bsel(runner, zi, episodes, seed, log_std, _BSEL_ACTION_MAPS[name])
        else:
            returns, final = _run_sb3(spec, zone, options, episodes, seed, log_std)
        check.learners[name] = {**_zone_result(final, zone), "wall_s": time.perf_counter() - t0}
        rows += [{"learner": name, "episode": i + 1, "return": r} for i, r in enumerate(returns)]
    check.curves = pd.DataFrame(rows)
    return check
