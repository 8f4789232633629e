"""``bsel ground-truth`` and ``bsel metrics``: the true values of policies simulated in the target building, and
how well each OPE method ranks against them (research reproduction: :mod:`bsel.experiments`)."""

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
    fail_exc,
    load_library,
    load_logs,
    resolve_building,
)
from bsel.objective import DEFAULT_OBJECTIVE

app = typer.Typer()


@command(app, "ground-truth")
def ground_truth_cmd(
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    start: str = typer.Option("01-15", "--start", help="first day MM-DD"),
    days: int = typer.Option(14, "--days", help="number of days"),
    protocol: str = typer.Option("all-zones", "--protocol", help="all-zones (one run per policy) or one-zone"),
    reward: str = typer.Option(DEFAULT_OBJECTIVE, "--objective", "--reward", help=OBJECTIVE_HELP),
    policies: int | None = typer.Option(None, "--policies", help="only N policies (first N, or --sample)"),
    sample: bool = typer.Option(False, "--sample", help="draw the N policies at random (seeded)"),
    seed: int = typer.Option(0, "--seed"),
    workers: int = typer.Option(2, "--workers", help="local Ray workers (0: no Ray)"),
    ray_address: str | None = typer.Option(None, "--ray-address", help="address of an existing Ray cluster"),
    db: Path = typer.Option(Path("results/bsel.duckdb"), "--db", help="DuckDB results file"),
    library_dir: Path | None = typer.Option(None, "--library", help=LIBRARY_HELP),
    library_set: str = typer.Option("", "--library-set", help=LIBRARY_SET_HELP),
    best: bool = typer.Option(
        False, "--best", help="then simulate Best GT (each zone's best policy, all together) against the default"
    ),
) -> None:
    """Simulate policies in the target building and store their true values (resumable sweep on Ray)."""
    from bsel.experiments.ground_truth import ground_truth_summary
    from bsel.store import ResultsStore

    spec = resolve_building(building, weather)
    library = load_library(library_dir, library_set, objective=reward)
    try:
        summary = ground_truth_summary(
            spec,
            library,
            ResultsStore(db),
            start,
            days,
            protocol,
            reward,
            policies,
            sample=sample,
            seed=seed,
            workers=workers,
            ray_address=ray_address,
            best=best,
        )
    except (KeyError, ValueError, FileNotFoundError) as exc:
        fail_exc(exc)
    if best:
        b = summary["best_gt"]
        typer.echo(
            f"Best GT: {b['total_kwh']:.1f} kWh against the default's {b['default_total_kwh']:.1f} "
            f"({100 * b['change_total_kwh']:+.1f} %), discomfort {b['discomfort_kh']:.2f} against "
            f"{b['default_discomfort_kh']:.2f} K*h per zone"
        )
    typer.echo(json.dumps(summary, default=str))


@command(app)
def metrics(
    logs: Path = typer.Argument(..., help="log CSV the rankings are computed from"),
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    start: str = typer.Option("01-15", "--start", help="ground-truth period start MM-DD"),
    days: int = typer.Option(14, "--days", help="ground-truth period length"),
    protocol: str = typer.Option("all-zones", "--protocol"),
    reward: str = typer.Option(DEFAULT_OBJECTIVE, "--objective", "--reward", help=OBJECTIVE_HELP),
    db: Path = typer.Option(Path("results/bsel.duckdb"), "--db", help="DuckDB results file"),
    library_dir: Path | None = typer.Option(None, "--library", help=LIBRARY_HELP),
    library_set: str = typer.Option("", "--library-set", help=LIBRARY_SET_HELP),
    out: Path | None = typer.Option(None, "--out", help="write the per-zone table as CSV"),
) -> None:
    """Spearman and normalised Regret@k of every method against the stored ground truth, per zone."""
    from bsel.experiments.ground_truth import metrics_for_logs
    from bsel.store import ResultsStore

    spec = resolve_building(building, weather)
    library = load_library(library_dir, library_set, objective=reward)
    table_of_logs = load_logs([logs], spec)
    try:
        table = metrics_for_logs(spec, library, ResultsStore(db), table_of_logs, start, days, protocol, reward)
    except (KeyError, ValueError, FileNotFoundError) as exc:
        fail_exc(exc)
    if out is not None:
        table.to_csv(out, index=False)
    summary = table.attrs.get("summary")
    typer.echo(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if summary is not None:
        typer.secho("\nmean over zones", bold=True)
        typer.echo(summary.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
