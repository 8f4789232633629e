"""``bsel finetune`` and ``bsel finetune-report``: per-zone PPO in the target building from the selected policies
or a reference method (:func:`bsel.workflows.finetune.run_finetune`), and the curves side by side."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from bsel.cli.common import (
    BUILDING_HELP,
    LIBRARY_HELP,
    LIBRARY_SET_HELP,
    OBJECTIVE_HELP,
    WEATHER_HELP,
    command,
    fail,
    fail_exc,
    load_library,
    load_logs,
    resolve_building,
)
from bsel.objective import DEFAULT_OBJECTIVE

app = typer.Typer()


@command(app)
def finetune(
    selection: Path = typer.Argument(..., help="selection.json (bsel select), or the guarded one from validation"),
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    episodes: int = typer.Option(10, "--episodes", help="training episodes"),
    start: str = typer.Option("01-01", "--start", help="first day of the episode MM-DD"),
    days: int = typer.Option(31, "--days", help="episode length in days"),
    objective: str = typer.Option(DEFAULT_OBJECTIVE, "--objective", help=OBJECTIVE_HELP),
    seeds: int = typer.Option(1, "--seeds", help="independent runs (seeds 0..N-1)"),
    methods: list[str] = typer.Option(
        ["transfer"],
        "--method",
        help="transfer (warm start from the selected policies), or a reference with the same budget: marl "
        "(per-zone PPO from scratch), sarl (one agent for all zones), ws-ma / ws-sa (both warm-started by "
        "behaviour cloning on --logs); repeatable",
    ),
    scratch: bool = typer.Option(False, "--scratch", help="same as --method marl"),
    logs: list[Path] = typer.Option([], "--logs", help="the building's log CSV file(s), for ws-ma and ws-sa"),
    validation: Path | None = typer.Option(
        None, "--validation", help="fine-tune the guarded assignment of this report"
    ),
    out: Path = typer.Option(Path("results/finetune"), "--out", help="folder of the runs (one per method and seed)"),
    workers: int = typer.Option(1, "--workers", help="runs in parallel on local Ray workers (1: one after another)"),
    ray_address: str | None = typer.Option(None, "--ray-address", help="run on this Ray cluster"),
    db: Path = typer.Option(Path("results/bsel.duckdb"), "--db", help="DuckDB results file"),
    library_dir: Path | None = typer.Option(None, "--library", help=LIBRARY_HELP),
    library_set: str = typer.Option("", "--library-set", help=LIBRARY_SET_HELP),
    gamma: float = typer.Option(
        0.99, "--gamma", help="PPO discount per 15-minute step (the `site` set was trained with 0.5)"
    ),
) -> None:
    """Per-zone PPO in the target building, warm-started from the selected policies, or a reference method with
    the same budget; a curve per episode, checkpoints and resume (run again to continue). Per-zone runs are saved
    in the library format with a selection.json that `bsel validate` and `bsel export` take (with --library
    pointing at the run folder). `bsel finetune-report` puts the curves side by side."""
    from bsel.provenance import command_line
    from bsel.selection import Selection
    from bsel.store import ResultsStore
    from bsel.workflows.finetune import FinetuneOptions, run_finetune

    try:
        options = FinetuneOptions(
            methods=("marl",) if scratch else tuple(dict.fromkeys(methods)),
            seeds=tuple(range(seeds)),
            start=start,
            days=days,
            episodes=episodes,
            objective=objective,
            gamma=gamma,
            workers=workers,
            ray_address=ray_address,
        )
    except ValueError as exc:
        fail_exc(exc)
    spec = resolve_building(building, weather)
    library = load_library(library_dir, library_set, selection=selection)
    sel = Selection.from_json(selection)
    sel.check_building(spec)
    sel.check_library(library)
    assignment = sel.assignment()
    if validation is not None:
        from bsel.validation import guarded_assignment

        try:
            guarded = guarded_assignment(validation, sel)
        except ValueError as exc:
            fail_exc(exc)
        fixed = guarded.fixed()
        if fixed:  # a refined zone holding a constant has no policy to train: it keeps the building's controller
            typer.echo(
                f"zones holding a constant fraction run the building's controller while training: {sorted(fixed)}"
            )
        assignment = guarded.assignment()
    log_table = load_logs(logs, spec) if logs else None
    try:
        options.configs()  # a bad setting is reported before anything runs
        runs = run_finetune(
            spec,
            sel,
            library,
            ResultsStore(db),
            options,
            out,
            assignment=assignment,
            logs=log_table,
            command=command_line(),
        )
    except ValueError as exc:
        fail_exc(exc)
    for run in runs:
        first, last = run.curve.iloc[0], run.curve.iloc[-1]
        joint = "" if run.per_zone else " (one agent for all zones: not exportable per zone)"
        typer.echo(
            f"{run.config.method} seed {run.config.seed}: objective energy {first['objective_energy']:.1f} (episode 0) "
            f"-> {last['objective_energy']:.1f} (episode {int(last['episode'])}); discomfort "
            f"{first['discomfort_kh']:.2f} -> {last['discomfort_kh']:.2f} K*h; wrote {run.folder}{joint}"
        )


@command(app, "finetune-report")
def finetune_report(
    folder: Path = typer.Argument(..., help="the --out folder of bsel finetune"),
    building: str | None = typer.Option(
        None, "--building", "-b", help=BUILDING_HELP + "; simulates the flat lines when --baseline is not given"
    ),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    baseline_file: Path | None = typer.Option(
        None, "--baseline", help="the JSON last line of `bsel baseline --json` for the same period and objective"
    ),
    workers: int = typer.Option(2, "--workers", help="parallel simulations of the flat lines"),
) -> None:
    """The retraining curves side by side against the default controller and the best fixed fraction; writes
    report.md and curves.csv into the folder."""
    from bsel.policies.curves import load_curves
    from bsel.validation.baseline import BaselineReport
    from bsel.workflows.baseline import uniform_baseline
    from bsel.workflows.finetune import curves_summary

    try:
        curves = load_curves(folder)
    except FileNotFoundError as exc:
        fail_exc(exc)
    if baseline_file is not None:
        try:
            lines = [ln for ln in baseline_file.read_text(encoding="utf-8").splitlines() if ln.startswith("{")]
            if not lines:
                raise ValueError(f"{baseline_file}: no JSON line (write it with bsel baseline --json)")
            baseline = BaselineReport.from_dict(json.loads(lines[-1]))
        except (OSError, ValueError) as exc:
            fail_exc(exc)
    elif building is not None:
        spec = resolve_building(building, weather)
        first = curves.iloc[0]
        baseline = uniform_baseline(
            spec, str(first["start"]), int(first["days"]), str(first["objective"]), workers=workers
        )
    else:
        fail("give --baseline FILE or --building B (to simulate the default and the fixed fractions)", 2)
    try:
        summary = curves_summary(folder, baseline)
    except ValueError as exc:
        fail_exc(exc)
    text = summary.to_markdown()
    (folder / "report.md").write_text(text + "\n", encoding="utf-8")
    summary.mean_curves.to_csv(folder / "curves.csv")
    typer.echo(text)
    typer.echo(f"wrote {folder / 'report.md'} and {folder / 'curves.csv'}")
