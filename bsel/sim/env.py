"""Gymnasium environments over the runner (EnergyPlus in a worker thread, like Sinergym).

:class:`MultiZoneEnv` exposes all VAV zones of a building: observation ``[Z, 6]`` (bsel.spaces order), action
``[Z]`` minimum fractions in [0.1, 1], per-zone rewards in ``info["zone_rewards"]`` (reward 3.1: minus the zone's
reheat energy of the step, kWh; 3.2 adds the zone's air-loop cooling energy) and their sum as the scalar reward.
:class:`SingleZoneEnv` is the view of one zone (the others follow the building's default controller); it passes
``gymnasium.utils.env_checker.check_env``. One episode is the patched period (a month by default).

The simulation runs in a worker thread whose controller callback hands each step's states to :meth:`step` through
queues and waits for the action; :meth:`reset` stops a running episode and starts a new simulation.
"""

from __future__ import annotations

import queue
import threading

import gymnasium as gym
import numpy as np

from bsel.sim.patch import PatchOptions
from bsel.sim.session import build_runner
from bsel.spaces import ACTION_HIGH, ACTION_LOW, STATE_DIM

STATE_LOW = np.array([-70.0, 0.0, 0.0, 0.0, -30.0, 0.0], dtype=np.float32)
STATE_HIGH = np.array([60.0, 1400.0, 23.0, 100.0, 70.0, 1.0], dtype=np.float32)
_STOP = object()


class _EpisodeStopped(Exception):
    """Raised inside the controller callback to end a simulation early (reset or close)."""


class MultiZoneEnv(gym.Env):
    """All VAV zones of a building as one environment (see the module docstring).

    Parameters
    ----------
    spec : a :class:`bsel.buildings.BuildingSpec`.
    options : patch options (period, variant).
    reward : ``"heating"`` (3.1) or ``"heating+cooling"`` (3.2).
    """

    metadata = {"render_modes": []}

    def __init__(self, spec, options: PatchOptions | None = None, reward: str = "heating"):
        if reward not in ("heating", "heating+cooling"):
            raise ValueError(f"reward must be 'heating' or 'heating+cooling', got {reward!r}")
        self.runner = build_runner(spec, options or PatchOptions())
        self.zones = self.runner.zones
        self.reward_kind = reward
        z = len(self.zones)
        self.observation_space = gym.spaces.Box(
            np.tile(STATE_LOW, (z, 1)), np.tile(STATE_HIGH, (z, 1)), dtype=np.float32
        )
        self.action_space = gym.spaces.Box(ACTION_LOW, ACTION_HIGH, shape=(z,), dtype=np.float32)
        self._thread: threading.Thread | None = None
        self._obs_q: queue.Queue = queue.Queue(maxsize=1)
        self._act_q: queue.Queue = queue.Queue(maxsize=1)
        self._last_obs = np.zeros((z, STATE_DIM), np.float32)
        self._last_info = None
        self.last_result = None

    # -- worker side ----------------------------------------------------------------------------------------
    def _controller(self, states, info):
        self._obs_q.put(("step", states, info))
        action = self._act_q.get()
        if action is _STOP:
            raise _EpisodeStopped
        return action

    def _work(self) -> None:
        try:
            result = self.runner.run(self._controller)
            self._obs_q.put(("done", result, None))
        except _EpisodeStopped:
            self._obs_q.put(("stopped", None, None))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller of step()/reset()
            self._obs_q.put(("error", exc, None))

    def _stop_episode(self) -> None:
        if self._thread is None:
            return
        while self._thread.is_alive():
            try:
                self._act_q.put(_STOP, timeout=0.1)
            except queue.Full:
                pass
            try:
                self._obs_q.get(timeout=0.1)
            except queue.Empty:
                pass
        self._thread.join()
        self._thread = None
        for q in (self._obs_q, self._act_q):
            while not q.empty():
                q.get_nowait()

    def _next(self):
        kind, payload, info = self._obs_q.get()
        if kind == "error":
            self._thread = None
            raise payload
        return kind, payload, info

    # -- gymnasium API --------------------------------------------------------------------------------------
    def _rewards(self, reheat: np.ndarray, cooling: np.ndarray) -> np.ndarray:
        return -(reheat + cooling) if self.reward_kind == "heating+cooling" else -reheat

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._stop_episode()
        self._thread = threading.Thread(target=self._work, name="bsel-energyplus", daemon=True)
        self._thread.start()
        kind, states, info = self._next()
        if kind != "step":
            raise RuntimeError("the simulation ended before its first step")
        self._last_obs = states.astype(np.float32)
        self._last_info = info
        return self._last_obs.copy(), {"timestamp": info.timestamp, "step": info.step}

    def step(self, action):
        if self._thread is None:
            raise RuntimeError("call reset() before step()")
        action = np.clip(np.asarray(action, dtype=float).reshape(len(self.zones)), ACTION_LOW, ACTION_HIGH)
        self._act_q.put(self._full_action(action))
        kind, payload, info = self._next()
        if kind == "step":
            zone_rewards = self._rewards(info.reheat_kwh, info.cooling_kwh)
            self._last_obs = payload.astype(np.float32)
            self._last_info = info
            out_info = {"zone_rewards": zone_rewards, "timestamp": info.timestamp, "step": info.step}
            return self._last_obs.copy(), float(zone_rewards.sum()), False, False, out_info
        # the run ended: the last step's energy is in the records
        result = payload
        self.last_result = result
        self._thread.join()
        self._thread = None
        last = result.records[result.records["timestamp"] == result.records["timestamp"].max()].set_index("zone")
        last = last.loc[self.zones]
        zone_rewards = self._rewards(last["reheat_kwh"].to_numpy(), last["cooling_kwh"].to_numpy())
        return self._last_obs.copy(), float(zone_rewards.sum()), True, False, {"zone_rewards": zone_rewards}

    def _full_action(self, action: np.ndarray) -> np.ndarray:
        return action

    def close(self) -> None:
        self._stop_episode()


class SingleZoneEnv(MultiZoneEnv):
    """One zone of a building; the other zones follow the building's default controller.

    Observation ``(6,)``, action ``(1,)`` in [0.1, 1], reward minus the zone's energy in the step (kWh).
    """

    def __init__(self, spec, zone: str, options: PatchOptions | None = None, reward: str = "heating"):
        super().__init__(spec, options, reward)
        if zone not in self.zones:
            raise KeyError(f"zone {zone!r} is not a VAV zone of {spec.key}; zones: {', '.join(self.zones)}")
        self.zone = zone
        self.zone_index = self.zones.index(zone)
        self.observation_space = gym.spaces.Box(STATE_LOW, STATE_HIGH, dtype=np.float32)
        self.action_space = gym.spaces.Box(ACTION_LOW, ACTION_HIGH, shape=(1,), dtype=np.float32)

    def _full_action(self, action: np.ndarray) -> np.ndarray:
        """``action`` is the placeholder of :meth:`step`: this zone's action at its index, the rest unused."""
        full = self._last_info.default_action.copy()
        full[self.zone_index] = action[self.zone_index]
        return full

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        return obs[self.zone_index], info

    def step(self, action):
        action = np.asarray(action, dtype=float).reshape(-1)
        if action.shape != (1,):
            raise ValueError(f"action must have shape (1,), got {action.shape}")
        placeholder = np.zeros(len(self.zones))
        placeholder[self.zone_index] = action[0]
        obs, _, terminated, truncated, info = super().step(placeholder)
        reward = float(info["zone_rewards"][self.zone_index])
        return obs[self.zone_index], reward, terminated, truncated, info
