"""``bsel experiments ppo-check / thesis / seasonality``: the thesis experiments and docs/THESIS_RESULTS.md."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from bsel.cli.common import (
    BUILDING_HELP,
    LIBRARY_HELP,
    STUDY_SET_HELP,
    WEATHER_HELP,
    command,
    fail_exc,
    load_library,
    resolve_building,
)

app = typer.Typer(
    name="experiments", help="Regenerate the thesis experiments (docs/THESIS_RESULTS.md).", no_args_is_help=True
)


@command(app, "ppo-check")
def experiments_ppo_check(
    building: str = typer.Option("A", "--building", "-b", help=BUILDING_HELP),
    zone: str = typer.Option("Perimeter_bot_ZN_3", "--zone", help="the one zone the learners control"),
    start: str = typer.Option("01-02", "--start", help="first day of the episode MM-DD"),
    days: int = typer.Option(7, "--days", help="episode length in days"),
    episodes: int = typer.Option(40, "--episodes", help="training episodes of each learner"),
    seed: int = typer.Option(0, "--seed"),
    learners: str = typer.Option(
        "",
        "--learners",
        help="comma-separated: bsel (sigmoid action map), bsel-clip (clip action map), sb3 (stable-baselines3); "
        "default all three",
    ),
    log_std_init: float | None = typer.Option(
        None, "--log-std-init", help="initial log-std of every learner (default -0.5)"
    ),
    out: Path | None = typer.Option(None, "--out", help="write the learning curves (CSV) here"),
    table_out: Path | None = typer.Option(
        None, "--table", help="write the final table (CSV; bsel library report shows a ppo_check.csv it finds)"
    ),
) -> None:
    """Does PPO learn the trivial optimum of one zone (minus its own reheat: the lowest fraction)? bsel's batched
    PPO against stable-baselines3's PPO with the same budget and settings, next to the default and a fixed 0.1."""
    from bsel.experiments.ppo_check import LEARNERS, single_zone_check

    spec = resolve_building(building, None)
    try:
        check = single_zone_check(
            spec,
            zone,
            start,
            days,
            episodes,
            seed,
            learners=tuple(x.strip() for x in learners.split(",") if x.strip()) or LEARNERS,
            log_std_init=log_std_init,
        )
    except ValueError as exc:
        fail_exc(exc)
    typer.echo(
        f"{spec.key} {zone}, {days} days from {start}, {episodes} episodes, seed {seed}: reward minus the zone's reheat"
    )
    typer.echo(check.table().to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    curves = check.curves.pivot(index="episode", columns="learner", values="return")
    typer.echo("training-episode return (minus the zone's reheat, kWh), every 5th episode:")
    typer.echo(curves.iloc[4::5].to_string(float_format=lambda v: f"{v:.2f}"))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        check.curves.to_csv(out, index=False)
        typer.echo(f"wrote {out}")
    if table_out is not None:
        table_out.parent.mkdir(parents=True, exist_ok=True)
        check.table().assign(building=spec.key, zone=zone, start=start, days=days, episodes=episodes, seed=seed).to_csv(
            table_out, index=False
        )
        typer.echo(f"wrote {table_out}")


@command(app, "thesis")
def experiments_thesis(
    budget: str = typer.Option("small", "--budget", help="tiny, small, medium or full"),
    out_dir: Path = typer.Option(Path("docs"), "--out", help="folder for THESIS_RESULTS.md and its plots"),
    parts: str = typer.Option(
        "headroom,ranking,transfer,retraining,seasonality",
        "--parts",
        help="comma-separated parts: headroom, ranking, transfer, retraining, seasonality (the cost is always written)",
    ),
    workers: int = typer.Option(2, "--workers", help="local Ray workers (0: no Ray)"),
    ray_address: str | None = typer.Option(None, "--ray-address"),
    db: Path = typer.Option(Path("results/bsel.duckdb"), "--db", help="DuckDB results file (resumable)"),
    library_dir: Path | None = typer.Option(None, "--library", help=LIBRARY_HELP),
    library_set: str = typer.Option("", "--library-set", help=STUDY_SET_HELP),
    policies: int | None = typer.Option(None, "--policies", help="override the budget's number of policies"),
) -> None:
    """The results document: headroom, ranking against exploration, transfer, retraining, seasonality and the cost
    of each; writes docs/THESIS_RESULTS.md with figures and CSVs. Resumable: simulations are found again in
    --db."""
    from bsel.experiments.thesis import run_thesis_experiments

    command = f"bsel experiments thesis --budget {budget} --parts {parts} --workers {workers}"
    if library_set:
        command += f" --library-set {library_set}"
    overrides = None
    if policies is not None:
        command += f" --policies {policies}"
        overrides = {"n_policies": policies}
    library = load_library(library_dir, library_set, objective="heating")
    result = run_thesis_experiments(
        out_dir,
        budget,
        overrides=overrides,
        library=library,
        store_path=db,
        workers=workers,
        ray_address=ray_address,
        parts=tuple(p.strip() for p in parts.split(",") if p.strip()),
        command=command,
    )
    typer.echo(
        json.dumps({k: v for k, v in result.items() if k in ("results", "figures", "wall_s", "cost")}, default=str)
    )


@command(app, "seasonality")
def experiments_seasonality(
    building: str = typer.Option("B_Denver", "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    budget: str = typer.Option("small", "--budget", help="tiny, small, medium or full (as bsel experiments thesis)"),
    workers: int = typer.Option(2, "--workers", help="local Ray workers (0: no Ray)"),
    ray_address: str | None = typer.Option(None, "--ray-address"),
    db: Path | None = typer.Option(None, "--db", help="DuckDB results file (resumable; default: nothing kept)"),
    library_dir: Path | None = typer.Option(None, "--library", help=LIBRARY_HELP),
    library_set: str = typer.Option("", "--library-set", help=STUDY_SET_HELP),
    policies: int | None = typer.Option(None, "--policies", help="override the budget's number of policies"),
    out: Path | None = typer.Option(None, "--out", help="write the per-chain rows (CSV) here"),
) -> None:
    """Part 5 of the results document on its own: the seasonality study (annual energy per approach, the oracle
    and its deployable replacements) under a budget of `bsel experiments thesis`, on the same policies. Prints
    the summary, then one JSON line with it."""
    from bsel.experiments.seasonality import seasonality_study
    from bsel.experiments.thesis import resolve_budget, seasonality_budget, study_library
    from bsel.store import ResultsStore

    spec = resolve_building(building, weather)
    try:
        thesis_budget = resolve_budget(budget, {"n_policies": policies} if policies is not None else None)
        sb = seasonality_budget(thesis_budget)
    except ValueError as exc:
        fail_exc(exc)
    library = study_library(load_library(library_dir, library_set, objective="heating"), thesis_budget)
    store = ResultsStore(db) if db is not None else None
    res = seasonality_study(spec, library, sb, store=store, workers=workers, ray_address=ray_address)
    summary = res.summary.assign(mean_mwh=res.summary["mean"] / 1000)
    typer.echo(
        f"{spec.key}, {res.n_policies} policies, budget {thesis_budget.name}: logs "
        f"{', '.join(f'{s} + {d} d' for s, d in sb.log_periods())}; energy summed over "
        f"{', '.join(f'{s} + {d} d' for s, d in res.periods)} ({res.wall_s:.0f} s)"
    )
    shown = summary[["approach", "oracle", "count", "mean_mwh", "change_vs_default"]]
    typer.echo(shown.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        res.rows.to_csv(out, index=False)
        typer.echo(f"wrote {out}")
    typer.echo(
        json.dumps(
            {
                "building": spec.key,
                "budget": thesis_budget.name,
                "n_policies": res.n_policies,
                "periods": [list(p) for p in res.periods],
                "summary": summary.drop(columns="mean_mwh").to_dict(orient="records"),
            },
            default=float,
        )
    )
