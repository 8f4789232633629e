"""Training the diverse policy library (``bsel library train``).

One training *run* = one environment variant x one diversity weight x one seed: the 15 zones of the source building
advance in one EnergyPlus simulation per episode (a month) and are updated together by :class:`BatchedPPO`.
Runs with ``w > 0`` are pushed away from the ``w = 0`` policies of the same variant and seed (METHOD.md 2), so the
``w = 0`` runs are trained first. Each finished run is written atomically to the library; an interrupted training
resumes with the runs that are not in the manifest yet. Runs go to a process pool, one simulation per core.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from bsel.comfort import zone_discomfort
from bsel.logs.schema import STEP_MINUTES
from bsel.objective import Objective, get_objective
from bsel.policies.library import DEFAULT_LIBRARY_DIR, PolicyLibrary, save_run
from bsel.policies.ppo import BatchedPPO, PPOConfig
from bsel.spaces import ACTION_HIGH, ACTION_LOW, ACTION_MAPS

#: Environment variants of the source building (METHOD.md 2): patch options of each.
VARIANTS: dict[str, dict[str, bool]] = {
    "base": {},
    "blinds": {"blinds": True},
    "nolunch": {"no_lunch_dip": True},
    "both": {"blinds": True, "no_lunch_dip": True},
}


@dataclass(frozen=True)
class TrainConfig:
    """Options of ``bsel library train``.

    Attributes
    ----------
    building : source building key (the library is trained on ``A``).
    start, days : the training episode: ``days`` from ``start`` (MM-DD); one month of January by default.
    episodes : training episodes per run.
    variants : environment variants (keys of :data:`VARIANTS`).
    weights : diversity weights w.
    seeds : seeds; run seed = seed * 1000 + variant index, identical across weights of a variant.
    workers : parallel runs (one EnergyPlus simulation per core).
    library_dir : where the library is written.
    learning_rate, n_steps, batch_size, n_epochs, gamma, log_std_init : PPO hyperparameters.
    extend : runs already in the library with fewer than ``episodes`` episodes are trained on from their saved
        policies up to ``episodes`` (without it they count as finished and are skipped).
    diversity_through_std : let the diversity term act on the log-std too (see
        :attr:`bsel.policies.ppo.PPOConfig.diversity_through_std`; off by default).
    init_action : the actor's output bias is initialised so that the initial mean action is this fraction (the
        source building's own minimum, 0.3): training starts near the default controller instead of at 0.55.
    init_actions : one initial mean action per seed position (the run of the i-th seed of ``seeds`` starts at
        ``init_actions[i % len(init_actions)]``), so that the runs start in several basins of the objective
        (docs/TRAINING.md: on A the objective is not monotone in the fraction); empty: every run at ``init_action``.
    start_margin : for the ``clip`` map, how many initial standard deviations past the bound a run that starts on a
        bound puts its mean (:meth:`bsel.policies.ppo.BatchedPPO.start_at`): its deterministic policy is then the
        bound itself until learning says otherwise; 0 (default) starts the mean on the bound. Needs ``clip``.
    objective : what the policies are trained for (:mod:`bsel.objective`): the thesis reward ``heating`` (the
        shipped set) or a whole-building objective such as ``site``; recorded per policy in the manifest.
    reward_scale : :attr:`bsel.policies.ppo.PPOConfig.reward_scale` (1 keeps the thesis set's training).
    action_map : :attr:`bsel.policies.ppo.PPOConfig.action_map`: ``sigmoid`` (the thesis set's squashing) or
        ``clip`` (stable-baselines3's clipped Gaussian on the rescaled box, which can sit on a bound; an initial
        action may then be the bound itself).
    credit : ``"zone"`` (default): each zone's agent gets its own zone reward (its share of the objective);
        ``"building"``: every agent gets the building's objective of the step divided by the number of zones
        (the true signal, shared: no agent is rewarded for moving energy onto another zone's share).
    command : the command that trains the library, recorded with every run (:func:`train_library` fills it in
        the calling process: a worker process runs under another command line).
    """

    building: str = "A"
    start: str = "01-01"
    days: int = 31
    episodes: int = 50
    variants: tuple[str, ...] = tuple(VARIANTS)
    weights: tuple[float, ...] = (0.0, 0.1, 1.0, 10.0)
    seeds: tuple[int, ...] = (0, 1)
    workers: int = field(default_factory=lambda: max(1, os.cpu_count() or 1))
    library_dir: str = str(DEFAULT_LIBRARY_DIR)
    learning_rate: float = 1e-3
    n_steps: int = 1024
    batch_size: int = 256
    n_epochs: int = 5
    gamma: float = 0.99
    log_std_init: float = -0.5
    init_action: float = 0.3
    init_actions: tuple[float, ...] = ()
    start_margin: float = 0.0
    diversity_through_std: bool = False
    extend: bool = False
    objective: str = "heating"
    reward_scale: float = 1.0
    credit: str = "zone"
    action_map: str = "sigmoid"
    command: str = ""

    def __post_init__(self):
        unknown = [v for v in self.variants if v not in VARIANTS]
        if unknown:
            raise ValueError(f"unknown variants {unknown}; choose from {list(VARIANTS)}")
        if self.episodes < 1:
            raise ValueError("episodes must be >= 1")
        check_ppo_settings(self)
        object.__setattr__(self, "objective", get_objective(self.objective).name)
        if self.action_map not in ACTION_MAPS:
            raise ValueError(f"action_map must be one of {list(ACTION_MAPS)}, got {self.action_map!r}")
        if self.action_map == "clip":  # the clipped Gaussian can sit on a bound
            bad = [a for a in (self.init_action, *self.init_actions) if not ACTION_LOW <= a <= ACTION_HIGH]
            where = f"within [{ACTION_LOW}, {ACTION_HIGH}]"
        else:  # the sigmoid reaches a bound only in the limit
            bad = [a for a in (self.init_action, *self.init_actions) if not ACTION_LOW < a < ACTION_HIGH]
            where = (
                f"strictly between {ACTION_LOW} and {ACTION_HIGH} (the sigmoid map reaches a bound only in the limit)"
            )
        if bad:
            raise ValueError(f"initial actions {bad} must lie {where}")
        if not (np.isfinite(self.start_margin) and self.start_margin >= 0):
            raise ValueError(f"start_margin must be a finite number >= 0, got {self.start_margin!r}")
        if self.start_margin and self.action_map != "clip":
            raise ValueError(
                f"start_margin={self.start_margin!r} needs action_map='clip' (the sigmoid map cannot sit on a bound)"
            )
        if self.credit not in ("zone", "building"):
            raise ValueError(f"credit must be 'zone' or 'building', got {self.credit!r}")


@dataclass(frozen=True)
class RunSpec:
    """One training run of the library grid."""

    variant: str
    weight: float
    seed: int
    init_action: float = 0.3
    """The actor's initial mean action (minimum fraction)."""

    @property
    def run_id(self) -> str:
        return f"{self.variant}_w{self.weight:g}_s{self.seed}"

    @property
    def reference_id(self) -> str:
        """The ``w = 0`` run this run is pushed away from."""
        return RunSpec(self.variant, 0.0, self.seed, self.init_action).run_id

    def ppo_seed(self) -> int:
        return self.seed * 1000 + list(VARIANTS).index(self.variant)


def plan_runs(config: TrainConfig) -> list[RunSpec]:
    """All runs of the grid, ``w = 0`` runs first."""
    starts = config.init_actions or (config.init_action,)
    runs = [
        RunSpec(v, float(w), int(s), float(starts[i % len(starts)]))
        for w in config.weights
        for v in config.variants
        for i, s in enumerate(config.seeds)
    ]
    return sorted(runs, key=lambda r: r.weight > 0)


#: The PPO hyperparameters a training or fine-tuning config carries under the same names as :class:`PPOConfig`.
PPO_SETTINGS = ("learning_rate", "n_steps", "batch_size", "n_epochs", "gamma", "log_std_init")


def ppo_settings(config) -> dict:
    """The :data:`PPO_SETTINGS` of a :class:`TrainConfig` or :class:`~bsel.policies.finetune.FinetuneConfig`."""
    return {name: getattr(config, name) for name in PPO_SETTINGS}


def check_ppo_settings(config) -> None:
    """Refuse a config whose :data:`PPO_SETTINGS` :class:`PPOConfig` would refuse (a ``ValueError`` naming each
    bad field), when the config is made rather than in a worker process later."""
    PPOConfig(**ppo_settings(config))


def _ppo_config(config: TrainConfig, run: RunSpec, start_episode: int = 0) -> PPOConfig:
    """PPO settings of a run; a continued run (``start_episode > 0``) gets its own deterministic seed."""
    return PPOConfig(
        **ppo_settings(config),
        diversity_weight=run.weight,
        diversity_through_std=config.diversity_through_std,
        reward_scale=config.reward_scale,
        action_map=config.action_map,
        seed=run.ppo_seed() + 1_000_003 * start_episode,
    )


class TrainingController:
    """Drives :class:`BatchedPPO` from the runner: the zone rewards of step k under the objective
    (:mod:`bsel.objective`; the thesis reward ``heating`` by default: minus the zone's reheat, kWh) arrive at
    step k+1."""

    def __init__(self, agent: BatchedPPO, objective: str | Objective = "heating", credit: str = "zone"):
        self.agent = agent
        self.objective = get_objective(objective)
        self.credit = credit
        #: the runner computes the zones' energy shares per step only for whole-building objectives
        self.needs_zone_energy = not self.objective.is_thesis

    def _credit(self, rewards: np.ndarray) -> np.ndarray:
        return np.full_like(rewards, rewards.mean()) if self.credit == "building" else rewards

    def __call__(self, states: np.ndarray, info) -> np.ndarray:
        if info.step > 0:
            self.agent.observe(self._credit(self.objective.step_rewards_from_info(info)), done=False)
        return self.agent.act(states)

    def finish(self, records: pd.DataFrame, zones: Sequence[str]) -> None:
        """Deliver the last step's reward (read from the run's records) and end the episode."""
        self.agent.observe(self._credit(last_step_rewards(self.objective, records, zones)), done=True)


def last_step_rewards(objective: Objective, records: pd.DataFrame, zones: Sequence[str]) -> np.ndarray:
    """Zone rewards ``[Z]`` of a run's last step (which no later callback reports), from its records."""
    last = records[records["timestamp"] == records["timestamp"].max()].set_index("zone").loc[list(zones)]
    columns = {c: last[c].to_numpy() for c in last.columns if c.endswith("_kwh")}
    if {"heating_setpoint_c", "cooling_setpoint_c"} <= set(last.columns):
        columns["discomfort_kh"] = zone_discomfort(last, STEP_MINUTES / 60).to_numpy()
    return objective.zone_rewards(columns)


def train_run(config: TrainConfig, run: RunSpec, log_path: str | None = None) -> dict:
    """Train one run and save it to the library; returns a summary. Runs in a worker process."""
    import torch

    from bsel.buildings import get_building
    from bsel.provenance import code_version, command_line
    from bsel.sim import PatchOptions, build_runner

    torch.set_num_threads(1)
    started = time.perf_counter()
    spec = get_building(config.building)
    # the library is trained over the whole action range on the source building, so that it holds behaviours
    # for any target's floor; the target's floor applies where the policies run (validation, fine-tuning, export)
    options = PatchOptions(start=config.start, days=config.days, ventilation_floor=False, **VARIANTS[run.variant])
    runner = build_runner(spec, options)
    zones = runner.zones
    continuing = config.extend and run.run_id in finished_runs(config.library_dir)
    library = PolicyLibrary.load(config.library_dir) if continuing or run.weight > 0 else None
    prior = _prior_run(config, run, zones, library) if continuing else None
    start_episode = prior["episodes"] if prior else 0
    agent = BatchedPPO(len(zones), _ppo_config(config, run, start_episode), zone_names=zones)
    if prior:
        agent.load_policies(prior["bank"], prior["episodes"] * runner.patched.n_steps, prior["states"])
    else:
        agent.start_at(run.init_action, config.start_margin)
    if run.weight > 0:
        refs = _run_indices_by_zone(library, run.reference_id, zones, f"run {run.run_id}: reference run")
        agent.set_diversity_references([library.bank.subset([i]) for i in refs])
    controller = TrainingController(agent, config.objective, config.credit)
    objective = get_objective(config.objective)
    curve_rows = prior["curve"] if prior else []
    log = open(log_path, "a") if log_path else None  # noqa: SIM115 - closed below
    try:
        for episode in range(start_episode + 1, config.episodes + 1):
            t0 = time.perf_counter()
            result = runner.run(controller)
            controller.finish(result.records, zones)
            returns = agent.episode_returns[-1]
            last = agent.history[-1] if agent.history else {}
            for zone, ret in zip(zones, returns, strict=True):
                curve_rows.append({"run_id": run.run_id, "episode": episode, "zone": zone, "return": float(ret)})
            if log:
                log.write(
                    f"{run.run_id} episode {episode}/{config.episodes}: mean return {returns.mean():.2f} kWh-, "
                    f"diversity {np.nanmean(last.get('diversity', [np.nan])):.3g}, "
                    f"HVAC {result.kpis.total_kwh:.0f} kWh (electricity {result.kpis.hvac_electricity_kwh:.0f}, "
                    f"gas {result.kpis.gas_kwh:.0f}), discomfort {result.kpis.discomfort_kh:.2f} K*h, "
                    f"{objective.name} {objective.energy(result.kpis.to_dict()):.0f}, "
                    f"{time.perf_counter() - t0:.1f} s\n"
                )
                log.flush()
        # deterministic evaluation of the trained policies and of the default controller, same variant
        policies = agent.export_policies()
        evaluation = runner.run(lambda s, i: agent.predict(s, deterministic=True))
        default = runner.run(None)
    finally:
        if log:
            log.close()
    zk = evaluation.zone_kpis.set_index("zone")
    dk = default.zone_kpis.set_index("zone")
    final = agent.episode_returns[-1]
    rows = [
        {
            "zone": zone,
            "variant": run.variant,
            "diversity_weight": run.weight,
            "seed": run.seed,
            "episodes": config.episodes,
            "final_return": float(final[i]),
            "source_hvac_kwh": evaluation.kpis.hvac_electricity_kwh,
            "source_discomfort_kh": float(zk.loc[zone, "discomfort_kh"]),
            "default_hvac_kwh": default.kpis.hvac_electricity_kwh,
            "default_discomfort_kh": float(dk.loc[zone, "discomfort_kh"]),
            "source_zone_reheat_kwh": float(zk.loc[zone, "reheat_kwh"]),
            "default_zone_reheat_kwh": float(dk.loc[zone, "reheat_kwh"]),
            "source_gas_kwh": evaluation.kpis.gas_kwh,
            "default_gas_kwh": default.kpis.gas_kwh,
            "source_mean_discomfort_kh": evaluation.kpis.discomfort_kh,
            "default_mean_discomfort_kh": default.kpis.discomfort_kh,
            "objective": objective.name,
            "source_total_kwh": evaluation.kpis.total_kwh,
            "default_total_kwh": default.kpis.total_kwh,
            "source_objective_value": objective.value(evaluation.kpis.to_dict()),
            "default_objective_value": objective.value(default.kpis.to_dict()),
        }
        for i, zone in enumerate(zones)
    ]
    library_dir = Path(config.library_dir)
    run_config = {"train": dataclasses.asdict(config), "ppo": agent.config_dict(), "run": dataclasses.asdict(run)}
    if prior:
        run_config["continued_from"] = prior["info"]
    save_run(
        library_dir,
        run.run_id,
        policies,
        rows,
        agent.visited_states(),
        command=config.command or command_line(),
        git_commit=code_version(),
        config=run_config,
    )
    curves_dir = library_dir / "curves"
    curves_dir.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(curve_rows).to_csv(curves_dir / f"{run.run_id}.csv", index=False)
    history = (prior["updates"] if prior else []) + [dict(h) for h in agent.history]
    (curves_dir / f"{run.run_id}.updates.json").write_text(json.dumps(history, default=float))
    return {
        "run_id": run.run_id,
        "seconds": time.perf_counter() - started,
        "hvac_kwh": evaluation.kpis.hvac_electricity_kwh,
        "default_hvac_kwh": default.kpis.hvac_electricity_kwh,
    }


def _run_indices_by_zone(library: PolicyLibrary, run_id: str, zones: Sequence[str], what: str) -> list[int]:
    """Library indices of run ``run_id``'s policies, one per zone in ``zones`` order (``what`` names the run in
    errors)."""
    idx = library.filter(run_id=run_id)
    if len(idx) == 0:
        raise RuntimeError(f"{what} {run_id} is not in the library {library.directory}")
    by_zone = dict(zip(library.manifest["zone"].iloc[idx], idx, strict=True))
    missing = [z for z in zones if z not in by_zone]
    if missing:
        raise RuntimeError(f"{what} {run_id} in {library.directory} has no policy for zones {missing}")
    return [int(by_zone[z]) for z in zones]


def _prior_run(config: TrainConfig, run: RunSpec, zones: Sequence[str], library: PolicyLibrary) -> dict:
    """What a continued run starts from (the run as it is in ``library``).

    Returns ``episodes`` trained so far, the run's policies in zone order (``bank``), their visited states
    ``[Z, K, 6]``, the learning-curve rows and update records so far and the run's ``library.json`` entry.
    """
    order = _run_indices_by_zone(library, run.run_id, zones, "continued run")
    episodes = int(library.manifest["episodes"].iloc[order].max())
    if episodes >= config.episodes:
        raise ValueError(f"run {run.run_id} already has {episodes} episodes; extend asks for {config.episodes}")
    curves = Path(config.library_dir) / "curves"
    curve_file, updates_file = curves / f"{run.run_id}.csv", curves / f"{run.run_id}.updates.json"
    curve = pd.read_csv(curve_file).to_dict("records") if curve_file.exists() else []
    updates = json.loads(updates_file.read_text()) if updates_file.exists() else []
    return {
        "episodes": episodes,
        "bank": library.bank.subset(order),
        "states": library.visited_states(order),
        "curve": [r for r in curve if int(r["episode"]) <= episodes],
        "updates": updates,
        "info": {k: v for k, v in library.info.get("runs", {}).get(run.run_id, {}).items() if k != "config"}
        | {"episodes": episodes},
    }


def _train_run_star(args):
    return train_run(*args)


def finished_runs(library_dir: str | Path) -> dict[str, int]:
    """Runs in the library's manifest and the episodes each was trained for."""
    manifest = Path(library_dir) / "manifest.csv"
    if not manifest.exists():
        return {}
    frame = pd.read_csv(manifest, usecols=["run_id", "episodes"])
    return {str(k): int(v) for k, v in frame.groupby("run_id")["episodes"].max().items()}


def train_library(
    config: TrainConfig, *, log_path: str | None = None, show_progress: bool = True, ray_address: str | None = None
) -> list[dict]:
    """Train every run of the grid that is not in the library yet (w = 0 runs first); returns run summaries.

    With ``config.workers > 1`` or a ``ray_address`` the runs are Ray tasks (:func:`bsel.parallel.execute`:
    a local Ray of ``config.workers`` CPUs, or the cluster at ``ray_address``, whose workers must see the library
    folder); each task saves its run into the library as it finishes, so an interrupted training resumes with the
    runs not yet saved.
    """
    from tqdm import tqdm

    from bsel.provenance import command_line

    config = dataclasses.replace(config, command=config.command or command_line())
    runs = plan_runs(config)
    done = finished_runs(config.library_dir)
    todo = [r for r in runs if r.run_id not in done or (config.extend and done[r.run_id] < config.episodes)]
    summaries: list[dict] = []
    bar = tqdm(total=len(runs), initial=len(runs) - len(todo), desc="library runs", disable=not show_progress)
    for phase in (
        [r for r in todo if r.weight == 0],
        [r for r in todo if r.weight > 0],
    ):
        if not phase:
            continue
        workers = max(1, min(config.workers, len(phase)))
        if workers == 1 and ray_address is None:
            for run in phase:
                summary = train_run(config, run, log_path)
                summaries.append(summary)
                bar.update(1)
                bar.set_postfix_str(summary["run_id"])
            continue
        from bsel.parallel import execute

        for _item, summary in execute(
            _train_run_star,
            [(config, r, log_path) for r in phase],
            workers=workers,
            ray_address=ray_address,
            progress=False,
            desc="library runs",
        ):
            summaries.append(summary)
            bar.update(1)
            bar.set_postfix_str(summary["run_id"])
    bar.close()
    return summaries
