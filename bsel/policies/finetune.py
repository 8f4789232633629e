"""Fine-tuning in the target building: per-zone PPO warm-started from the selected policies.

The third part of the method after the library and the selection: start from the policies the selection picked
(weights, log-std and observation statistics) and train them on in the target model for a bounded number of
episodes under the objective (method ``transfer``). The references train with the same budget, episode
definition and objective (:data:`METHODS`): per-zone PPO from scratch (``marl``), one PPO agent for all zones
from scratch (``sarl``, :mod:`bsel.policies.joint`), and both warm-started by behaviour cloning on the
building's logs (``ws-ma``, ``ws-sa``, :mod:`bsel.policies.cloning`).

Each episode is one simulation of the period under the exploring policies, followed by PPO updates; after every
episode the deterministic policies are evaluated in a second simulation, so the curve reports what the policies
would do if deployed then (episode 0: the warm start itself, before any update). Zones the selection leaves to the
default controller run it throughout. After every episode the policies are saved (per-zone methods: in the
library format, run ``finetuned`` in ``out_dir``, exportable; the joint agent: ``joint.safetensors``) with the
curve (``curve.csv``), so a killed run resumes from its last finished episode (the optimiser's moments start
afresh on resume). With a results store, each evaluation is a stored run (kind ``finetune``, variant = the
method, ``label`` = the run folder's name) whose KPIs make the curve.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bsel.logs.loader import LogTable
from bsel.objective import DEFAULT_OBJECTIVE, Objective, get_objective
from bsel.policies.cloning import clone_joint_policy, clone_zone_policies, logged_steps
from bsel.policies.joint import JointAgent, JointTrainingController, joint_predictor
from bsel.policies.library import PolicyLibrary, save_run
from bsel.policies.ppo import BatchedPPO, PPOConfig
from bsel.policies.train import TrainingController, check_ppo_settings, ppo_settings

__all__ = [
    "FINETUNE_RUN",
    "JOINT_CHECKPOINT",
    "METHODS",
    "FinetuneConfig",
    "finetune",
    "finetune_task",
    "finetuned_selection",
    "store_evaluations",
]

#: Run id of the fine-tuned policies inside ``out_dir``.
FINETUNE_RUN = "finetuned"
#: The joint agent's checkpoint inside ``out_dir``.
JOINT_CHECKPOINT = "joint.safetensors"

#: The fine-tuning methods and the references trained with the same budget: name -> what it is.
METHODS = {
    "transfer": "the selected library policies, trained on in the building (warm start from the library)",
    "marl": "per-zone PPO from scratch (MARL)",
    "ws-ma": "per-zone PPO warm-started by behaviour cloning on the building's logs (WS-MA)",
    "sarl": "one PPO agent for all zones from scratch (SARL)",
    "ws-sa": "one PPO agent for all zones warm-started by behaviour cloning on the logs (WS-SA)",
}
#: Methods that train one agent per zone (their policies are saved in the library format and exportable).
PER_ZONE_METHODS = ("transfer", "marl", "ws-ma")
#: Methods that start from behaviour cloning on the logs.
CLONING_METHODS = ("ws-ma", "ws-sa")


@dataclass(frozen=True)
class FinetuneConfig:
    """Options of ``bsel finetune``.

    Attributes
    ----------
    start, days : the episode: ``days`` from ``start`` (MM-DD) in the target building.
    episodes : training episodes (each followed by a deterministic evaluation).
    objective : what is trained for (:mod:`bsel.objective`; ``site`` by default).
    seed : seed of PPO's sampling and of a from-scratch initialisation.
    method : one of :data:`METHODS` (``transfer``: start from the selected policies).
    learning_rate, n_steps, batch_size, n_epochs, gamma : PPO hyperparameters.
    init_action : initial mean action of fresh policies (``marl``, ``sarl``).
    log_std_init : initial log-std of fresh or cloned policies (``transfer`` keeps the library policies' own).
    """

    start: str = "01-01"
    days: int = 31
    episodes: int = 10
    objective: str = DEFAULT_OBJECTIVE
    seed: int = 0
    method: str = "transfer"
    learning_rate: float = 3e-4
    n_steps: int = 1024
    batch_size: int = 256
    n_epochs: int = 5
    gamma: float = 0.99
    init_action: float = 0.3
    log_std_init: float = -0.5

    def __post_init__(self):
        if self.episodes < 1:
            raise ValueError("episodes must be >= 1")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        check_ppo_settings(self)
        object.__setattr__(self, "objective", get_objective(self.objective).name)


def _curve_row(episode: int, kpis: dict[str, float], objective: Objective, seconds: float) -> dict[str, Any]:
    return {
        "episode": episode,
        "objective_energy": objective.energy(kpis),
        "objective_value": objective.value(kpis),
        "total_kwh": kpis["total_kwh"],
        "hvac_electricity_kwh": kpis["hvac_electricity_kwh"],
        "gas_kwh": kpis["gas_kwh"],
        "district_heating_kwh": kpis["district_heating_kwh"],
        "district_cooling_kwh": kpis["district_cooling_kwh"],
        "other_fuels_kwh": kpis["other_fuels_kwh"],
        "discomfort_kh": kpis["discomfort_kh"],
        "seconds": seconds,
    }


def finetune(
    spec,
    assignment: dict[str, str],
    library: PolicyLibrary | None,
    config: FinetuneConfig,
    out_dir: str | Path,
    *,
    logs: LogTable | None = None,
    store=None,
    evaluations: list | None = None,
    command: str | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> pd.DataFrame:
    """Fine-tune the policies of ``assignment`` in ``spec`` (or train a reference method); returns the curve.

    Parameters
    ----------
    spec : the target :class:`bsel.buildings.BuildingSpec`.
    assignment : zone -> policy id of ``library`` (zones not named keep the default controller). For the
        reference methods only the zones matter (the same zones are controlled).
    library : the library the ids belong to (needed by ``transfer`` only).
    config : :class:`FinetuneConfig`.
    out_dir : where the policies, ``curve.csv`` and ``finetune.json`` go; a run found there is resumed.
    logs : the building's logs (needed by the cloning methods ``ws-ma`` and ``ws-sa``).
    store : a :class:`~bsel.store.ResultsStore` to record each evaluation in, or ``None``.
    evaluations : a list to append each evaluation to instead (``{"episode", "kpis", "zones"}``, for a run in a
        worker process whose caller records them with :func:`store_evaluations`).

    Returns
    -------
    DataFrame
        One row per evaluated episode (0 = before any update): ``episode``, ``objective_energy``,
        ``objective_value``, the carriers' kWh, ``discomfort_kh``, ``seconds``.
    """
    import torch

    from bsel.provenance import code_version
    from bsel.sim import PatchOptions, build_runner

    torch.set_num_threads(1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    objective = get_objective(config.objective)
    runner = build_runner(spec, PatchOptions(start=config.start, days=config.days))
    zones = list(runner.zones)
    unknown = sorted(z for z in assignment if z not in zones)
    if unknown:
        raise ValueError(f"zones {', '.join(unknown)} are not VAV zones of {spec.model_path.name}")
    controlled = np.array([z in assignment and assignment[z] is not None for z in zones])
    if not controlled.any():
        raise ValueError("no zone has a policy to fine-tune")
    if config.method in CLONING_METHODS and logs is None:
        raise ValueError(f"method {config.method!r} clones the building's logs: pass the logs")
    steps = runner.patched.n_steps
    per_zone = config.method in PER_ZONE_METHODS
    curve_path, state_path = out / "curve.csv", out / "state.json"
    done = json.loads(state_path.read_text())["episode"] if state_path.exists() and curve_path.exists() else -1
    cloning = None
    if per_zone:
        agent = BatchedPPO(len(zones), PPOConfig(**ppo_settings(config), seed=config.seed), zone_names=zones)
        if done >= 0:  # resume from the last saved episode
            agent.load_policies(PolicyLibrary.load(out).bank.subset(np.arange(len(zones))), max(1, done * steps))
        elif config.method == "transfer":
            _load_selected(agent, assignment, library, zones, controlled, steps)
        elif config.method == "marl":
            agent.start_at(config.init_action)
        else:
            chosen = [z for z, c in zip(zones, controlled, strict=True) if c]
            cloning = clone_zone_policies(agent, logged_steps(logs, chosen))
        predict = agent.predict
        controller = TrainingController(agent, objective)
    else:
        chosen = [z for z, c in zip(zones, controlled, strict=True) if c]
        joint = JointAgent(chosen, ppo_settings(config), seed=config.seed, init_action=config.init_action)
        if done >= 0:
            joint.load(out / JOINT_CHECKPOINT)
        elif config.method == "ws-sa":
            cloning = clone_joint_policy(joint, logged_steps(logs, chosen))
        predict = joint_predictor(joint, controlled)
        controller = JointTrainingController(joint, objective, controlled)
    curve = pd.read_csv(curve_path).query("episode <= @done").to_dict("records") if done >= 0 else []

    def masked(act: Callable[[np.ndarray, Any], np.ndarray]):
        """The controller ``act(states, info)`` in the zones with a policy, the default controller elsewhere."""

        def run_controller(states, info):
            actions = np.asarray(act(states, info), dtype=float)
            return np.where(controlled, actions, info.default_action)

        run_controller.needs_zone_energy = getattr(act, "needs_zone_energy", False)  # the runner's per-step shares
        return run_controller

    def evaluate(episode: int) -> dict[str, Any]:
        t0 = time.perf_counter()
        result = runner.run(masked(lambda s, _info: predict(s, deterministic=True)))
        kpis = result.kpis.to_dict()
        zones_frame = result.zone_kpis[["zone", "reheat_kwh", "cooling_kwh", "discomfort_kh", "hvac_kwh"]]
        record = {"episode": episode, "kpis": kpis, "zones": zones_frame.to_dict("records")}
        if store is not None:
            store_evaluations(store, spec.key, config, assignment, out.name, [record])
        if evaluations is not None:
            evaluations.append(record)
        return _curve_row(episode, kpis, objective, time.perf_counter() - t0)

    def save(episode: int) -> None:
        if per_zone:
            _save_zone_policies(agent, out, zones, assignment, config, objective, episode, spec, command)
        else:
            joint.save(out / JOINT_CHECKPOINT)
        pd.DataFrame(curve).to_csv(curve_path, index=False)
        state_path.write_text(json.dumps({"episode": episode}) + "\n")

    if not curve:
        curve.append(evaluate(0))
        save(0)
        done = 0
    train = masked(controller)
    for episode in range(done + 1, config.episodes + 1):
        if progress is not None:
            progress(episode - 1, config.episodes, f"episode {episode}")
        result = runner.run(train)
        controller.finish(result.records, zones)
        curve.append(evaluate(episode))
        save(episode)
    if progress is not None:
        progress(config.episodes, config.episodes, "done")
    record = {
        "format": "bsel-finetune/1",
        "method": config.method,
        "building": spec.fingerprint,
        "config": dataclasses.asdict(config),
        "assignment": {z: f"{FINETUNE_RUN}/{i}" for i, z in enumerate(zones) if controlled[i]} if per_zone else None,
        "controlled_zones": [z for z, c in zip(zones, controlled, strict=True) if c],
        "source_assignment": {z: p for z, p in assignment.items() if p is not None},
        "code_version": code_version(),
        "command": command,
    }
    if cloning is not None:
        record["cloning"] = cloning.to_dict()
    elif (out / "finetune.json").exists():  # a resumed cloning run keeps the fit measured at its start
        previous = json.loads((out / "finetune.json").read_text())
        if "cloning" in previous:
            record["cloning"] = previous["cloning"]
    (out / "finetune.json").write_text(json.dumps(record, indent=2) + "\n")
    return pd.DataFrame(curve)


def store_evaluations(store, building: str, config: FinetuneConfig, assignment, label: str, evaluations) -> None:
    """Record evaluations (``{"episode", "kpis", "zones"}``) as runs of kind ``finetune`` (variant: the method,
    label: the run folder's name)."""
    for ev in evaluations:
        run_id = store.start_run(
            "finetune",
            building,
            config.method,
            {"episode": ev["episode"], "config": dataclasses.asdict(config), "assignment": dict(assignment)},
            label=label,
        )
        store.finish_run(run_id, ev["kpis"], pd.DataFrame(ev["zones"]), None)


def finetune_task(item: tuple) -> tuple[list[dict], list[dict]]:
    """One fine-tuning run in a worker process (Ray): ``item = (spec, assignment, library, config, out_dir,
    logs, command)`` where ``library`` is a folder, ``(name, folder)`` pairs (:attr:`PolicyLibrary.folders`) or
    None; returns the curve's rows and the evaluations for the caller to store."""
    from bsel.policies.sets import load_library_folders

    spec, assignment, source, config, out_dir, logs, command = item
    if source is None:
        library = None
    elif isinstance(source, str | os.PathLike):
        library = PolicyLibrary.load(source)
    else:
        library = load_library_folders(source)
    evaluations: list[dict] = []
    curve = finetune(spec, assignment, library, config, out_dir, logs=logs, evaluations=evaluations, command=command)
    return curve.to_dict("records"), evaluations


def _load_selected(agent: BatchedPPO, assignment, library, zones, controlled, steps: int) -> None:
    """Copy the selected library policies into the per-zone agent (uncontrolled zones get any of them)."""
    if library is None:
        raise ValueError("a warm start needs the library the selection was made from")
    index_of = {pid: i for i, pid in enumerate(library.ids)}
    missing = sorted({p for p in assignment.values() if p is not None and p not in index_of})
    if missing:
        raise ValueError(f"policies not in the library: {', '.join(missing)}")
    first = next(index_of[assignment[z]] for z, c in zip(zones, controlled, strict=True) if c)
    rows = [index_of[assignment[z]] if c else first for z, c in zip(zones, controlled, strict=True)]
    agent.load_policies(library.bank.subset(np.array(rows)), steps)


def _save_zone_policies(agent, out, zones, assignment, config, objective, episode, spec, command) -> None:
    """The per-zone agent's policies in the library format (run :data:`FINETUNE_RUN`)."""
    from bsel.provenance import code_version

    rows = [
        {
            "zone": z,
            "variant": "target",
            "diversity_weight": 0.0,
            "seed": config.seed,
            "episodes": episode,
            "final_return": float(agent.episode_returns[-1][i]) if agent.episode_returns else float("nan"),
            "source_policy": assignment.get(z) if config.method == "transfer" else None,
            "objective": objective.name,
        }
        for i, z in enumerate(zones)
    ]
    save_run(
        out,
        FINETUNE_RUN,
        agent.export_policies(),
        rows,
        agent.visited_states(),
        command=command,
        git_commit=code_version(),
        config={"finetune": dataclasses.asdict(config), "building": spec.fingerprint},
    )


def finetuned_selection(selection, assignment: dict[str, str | None], folder: str | Path, zone_names):
    """The :class:`~bsel.selection.Selection` of a per-zone run's fine-tuned policies (library: the run folder):
    every zone of ``assignment`` with a policy now points at its fine-tuned policy ``finetuned/<zone index>``
    (``zone_names``: the building's VAV zones, in the order the run saved them)."""
    tuned = PolicyLibrary.load(folder)
    index = {z: i for i, z in enumerate(zone_names)}
    zones = {
        z: dataclasses.replace(zs, policy_id=f"{FINETUNE_RUN}/{index[z]}", policy_index=index[z])
        for z, zs in selection.zones.items()
        if assignment.get(z)
    }
    record = {"name": Path(folder).name, "n_policies": len(tuned), "digest": tuned.digest}
    return dataclasses.replace(selection, zones=zones, library=record)
