"""Fine-tuning as one job: per-zone PPO in the target building warm-started from the selected policies, or a
reference method with the same budget, one run per method and seed (in parallel on Ray with ``workers > 1``).
``bsel finetune`` and the app's Fine-tune page run :func:`run_finetune`; :func:`curves_summary` is
``bsel finetune-report``'s table; :func:`check_finetuned` validates the fine-tuned policies with the guard."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from bsel.objective import DEFAULT_OBJECTIVE
from bsel.policies.finetune import (
    CLONING_METHODS,
    METHODS,
    PER_ZONE_METHODS,
    FinetuneConfig,
    finetune,
    finetune_task,
    finetuned_selection,
    store_evaluations,
)
from bsel.selection.assignment import fixed_fraction

__all__ = ["FinetuneOptions", "FinetuneRun", "check_finetuned", "curves_summary", "run_finetune"]


@dataclass(frozen=True)
class FinetuneOptions:
    """What to train.

    Attributes
    ----------
    methods : names of :data:`bsel.policies.finetune.METHODS` (``transfer``: from the selected policies).
    seeds : the seeds of the independent runs of each method.
    start, days, episodes, objective, gamma : as :class:`~bsel.policies.finetune.FinetuneConfig`.
    workers : runs in parallel (1: one after another in this process).
    ray_address : a Ray cluster to run them on.
    """

    methods: tuple[str, ...] = ("transfer",)
    seeds: tuple[int, ...] = (0,)
    start: str = "01-01"
    days: int = 31
    episodes: int = 10
    objective: str = DEFAULT_OBJECTIVE
    gamma: float = 0.99
    workers: int = 1
    ray_address: str | None = None

    def __post_init__(self) -> None:
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise ValueError(f"--method: unknown method(s) {', '.join(unknown)}; expected one of {', '.join(METHODS)}")

    def configs(self) -> list[FinetuneConfig]:
        """One :class:`~bsel.policies.finetune.FinetuneConfig` per method and seed (``ValueError`` on a bad
        setting)."""
        return [
            FinetuneConfig(
                start=self.start,
                days=self.days,
                episodes=self.episodes,
                objective=self.objective,
                seed=seed,
                method=method,
                gamma=self.gamma,
            )
            for method in dict.fromkeys(self.methods)
            for seed in self.seeds
        ]


@dataclass
class FinetuneRun:
    """One run of :func:`run_finetune`: its ``config``, its ``folder`` (policies, ``curve.csv``, and for a
    per-zone method a ``selection.json`` that ``bsel validate`` and ``bsel export`` take) and its ``curve``
    (one row per evaluated episode, :func:`bsel.policies.finetune.finetune`)."""

    config: FinetuneConfig
    folder: Path
    curve: pd.DataFrame = field(repr=False)

    @property
    def per_zone(self) -> bool:
        """Whether the run trained one agent per zone (exportable per zone)."""
        return self.config.method in PER_ZONE_METHODS


def training_assignment(assignment: Mapping[str, str | None]) -> dict[str, str | None]:
    """The zones to train and their starting policies: a zone holding a constant fraction (a refined pick)
    has no policy to train and runs the building's controller while training (``None``)."""
    return {z: (None if fixed_fraction(p) is not None else p) for z, p in assignment.items()}


def run_finetune(
    spec,
    selection,
    library,
    store,
    options: FinetuneOptions,
    out_root: str | Path,
    *,
    assignment: Mapping[str, str | None] | None = None,
    logs=None,
    command: str | None = None,
    progress: Callable[[float, int, str], None] | None = None,
) -> list[FinetuneRun]:
    """Train every method and seed of ``options`` into ``out_root / f"{method}_s{seed}"``.

    Parameters
    ----------
    spec, selection, library : the building, the :class:`~bsel.selection.Selection` and its library.
    store : a :class:`~bsel.store.ResultsStore` for every evaluation (``None``: none recorded).
    options : :class:`FinetuneOptions`.
    out_root : the folder of the runs; a run found there is resumed.
    assignment : zone -> policy id to start from (default: the selection's; a guarded one after validation).
    logs : the building's :class:`~bsel.logs.LogTable` (the cloning methods need it).
    command : the command line recorded with the runs.
    progress : ``progress(done, n_runs, message)``, ``done`` fractional within a run run in this process.
    """
    chosen = training_assignment(selection.assignment() if assignment is None else assignment)
    if logs is None and any(m in CLONING_METHODS for m in options.methods):
        raise ValueError("--logs: the cloning methods (ws-ma, ws-sa) need the building's logs")
    out_root = Path(out_root)
    runs = [(c, out_root / f"{c.method}_s{c.seed}") for c in options.configs()]
    curves: dict[Path, pd.DataFrame] = {}
    if options.workers > 1 or options.ray_address:  # one run per worker; the store is written here
        from bsel.parallel import execute

        folders = library.folders if any(c.method == "transfer" for c, _ in runs) else None
        items = [(spec, chosen, folders, c, f, logs, command) for c, f in runs]
        for n, (item, (rows, evaluations)) in enumerate(
            execute(
                finetune_task, items, workers=options.workers, ray_address=options.ray_address, desc="fine-tuning runs"
            )
        ):
            if store is not None:
                store_evaluations(store, spec.key, item[3], chosen, item[4].name, evaluations)
            curves[item[4]] = pd.DataFrame(rows)
            if progress is not None:
                progress(n + 1, len(runs), f"{item[3].method} seed {item[3].seed} done")
    else:
        for i, (config, folder) in enumerate(runs):

            def report(done, total, message, i=i, method=config.method):
                if progress is not None:
                    progress(i + (done / total if total else 0.0), len(runs), f"{method}: {message} of {total}")

            curves[folder] = finetune(
                spec, chosen, library, config, folder, logs=logs, store=store, command=command, progress=report
            )
    zone_names = spec.load().zone_names
    out = []
    for config, folder in runs:
        run = FinetuneRun(config, folder, curves[folder])
        if run.per_zone:
            finetuned_selection(selection, chosen, folder, zone_names).to_json(folder / "selection.json")
        out.append(run)
    return out


def curves_summary(folder: str | Path, baseline):
    """The runs' curves under ``folder`` side by side against a
    :class:`~bsel.validation.baseline.BaselineReport` of the same period and objective
    (:func:`bsel.policies.curves.summarise_curves`)."""
    from bsel.policies.curves import load_curves, summarise_curves

    return summarise_curves(load_curves(folder), baseline)


def check_finetuned(spec, selection, run: FinetuneRun, store, options, assignment=None):
    """The fine-tuned policies of a per-zone ``run`` validated against the building's controller with the
    guard (:func:`bsel.workflows.validate.validate_selection` with ``options``, a
    :class:`~bsel.workflows.validate.ValidateOptions`); returns ``(selection of the fine-tuned policies,
    outcome)``."""
    from bsel.policies import PolicyLibrary
    from bsel.workflows.validate import validate_selection

    chosen = training_assignment(selection.assignment() if assignment is None else assignment)
    tuned = finetuned_selection(selection, chosen, run.folder, spec.load().zone_names)
    return tuned, validate_selection(spec, tuned, PolicyLibrary.load(run.folder), store, options)
