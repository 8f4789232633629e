"""The ``bsel`` command line (typer). Each command builds a config and calls the library; no algorithm lives here."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer

from bsel.buildings import BUILDING_KEYS, DEFAULT_BUILDING, get_building

app = typer.Typer(help="Policy selection for transfer learning in building control.", no_args_is_help=True)
logs_app = typer.Typer(help="Check and generate BMS logs.", no_args_is_help=True)
bench_app = typer.Typer(help="Benchmarks printing figures (last line: one JSON object).", no_args_is_help=True)
app.add_typer(logs_app, name="logs")
library_app = typer.Typer(help="Train, inspect and report on the policy library.", no_args_is_help=True)
app.add_typer(bench_app, name="bench")
app.add_typer(library_app, name="library")

BUILDING_HELP = f"bundled building ({', '.join(BUILDING_KEYS)}) or a model path (.idf/.epJSON) with --weather"
WEATHER_HELP = "EPW weather file (needed with a model path; overrides a bundled building's weather)"


def _fail(message: str) -> None:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(1)


def resolve_building(building: str, weather: Path | None):
    try:
        return get_building(building, weather)
    except (KeyError, FileNotFoundError, ValueError) as exc:
        _fail(str(exc).strip("'\""))


@app.command()
def buildings(as_json: bool = typer.Option(False, "--json", help="print JSON")) -> None:
    """List the bundled buildings with their zones and air loops."""
    out = []
    for key in BUILDING_KEYS:
        spec = get_building(key)
        model = spec.load()
        out.append(
            {
                "key": key,
                "description": spec.description,
                "model": spec.model_path.name,
                "weather": spec.weather_path.name,
                "north_axis_deg": spec.north_axis_deg,
                **model.summary(),
            }
        )
    if as_json:
        typer.echo(json.dumps(out, indent=2))
        return
    for b in out:
        typer.secho(f"{b['key']}: {b['description']}", bold=True)
        typer.echo(f"  model {b['model']}, weather {b['weather']}, rotation {b['north_axis_deg']:g} deg")
        typer.echo(f"  {b['zones']} VAV zones, {b['floor_area_m2']:.0f} m2, reheat {', '.join(b['reheat'])}")
        for loop, info in b["air_loops"].items():
            typer.echo(f"  loop {loop}: {', '.join(info['zones'])}")


@logs_app.command("check")
def logs_check(
    file: Path = typer.Argument(..., help="log CSV"),
    building: str = typer.Option(DEFAULT_BUILDING, "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
) -> None:
    """Validate a log CSV against the format and the building's zones; exit status 1 on errors."""
    from bsel.logs import check_logs

    spec = resolve_building(building, weather)
    table, issues = check_logs(file, zones=spec.load().zone_names)
    if issues:
        typer.secho(f"{file}: {len(issues)} problem(s)", fg=typer.colors.RED, err=True)
        for issue in issues[:50]:
            typer.echo(f"  {issue}", err=True)
        raise typer.Exit(1)
    summary = table.summary()
    typer.echo(json.dumps(summary, indent=2, default=str))


@logs_app.command("generate")
def logs_generate(
    building: str = typer.Argument(..., help=BUILDING_HELP),
    start: str = typer.Option("01-01", "--start", help="first day MM-DD"),
    days: int = typer.Option(14, "--days", help="number of days"),
    out: Path = typer.Option(..., "--out", help="output CSV"),
    explore: float = typer.Option(0.0, "--explore", help="band of random perturbation of the default fraction"),
    seed: int = typer.Option(0, "--seed"),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
) -> None:
    """Write default-controller logs simulated by EnergyPlus (plus a JSON sidecar with the command)."""
    from bsel.logs.generate import GenerateConfig, generate_logs

    spec = resolve_building(building, weather)
    try:
        config = GenerateConfig(start=start, days=days, explore_band=explore, seed=seed)
        command = f"bsel logs generate {building} --start {start} --days {days} --out {out}"
        if weather:
            command += f" --weather {weather}"
        if explore:
            command += f" --explore {explore:g} --seed {seed}"
        sidecar = generate_logs(spec, config, out, command=command)
    except ValueError as exc:
        _fail(str(exc))
    typer.echo(f"wrote {out} ({sidecar['rows']} rows, {len(sidecar['zones'])} zones) and {out.with_suffix('.json')}")


@library_app.command("train")
def library_train(
    episodes: int = typer.Option(25, help="training episodes (months) per run"),
    seeds: int = typer.Option(2, help="number of seeds (0..N-1)"),
    variants: str = typer.Option("base,blinds,nolunch,both", help="comma-separated environment variants"),
    weights: str = typer.Option("0,0.1,1,10", help="comma-separated diversity weights"),
    workers: int = typer.Option(0, help="parallel runs (0: one per core)"),
    library_dir: Path = typer.Option(Path("policy_library"), "--library", help="library folder"),
    building: str = typer.Option("A", "--building", "-b", help="source building"),
    start: str = typer.Option("01-01", help="episode start MM-DD"),
    days: int = typer.Option(31, help="episode length in days"),
    log: Path | None = typer.Option(None, help="append per-episode progress lines to this file"),
) -> None:
    """Train the diverse library (resumes: runs already in the manifest are skipped)."""
    import os

    from bsel.policies.train import TrainConfig, train_library

    try:
        config = TrainConfig(
            building=building,
            start=start,
            days=days,
            episodes=episodes,
            variants=tuple(v.strip() for v in variants.split(",") if v.strip()),
            weights=tuple(float(w) for w in weights.split(",") if w.strip()),
            seeds=tuple(range(seeds)),
            workers=workers or max(1, os.cpu_count() or 1),
            library_dir=str(library_dir),
        )
    except ValueError as exc:
        _fail(str(exc))
    summaries = train_library(config, log_path=str(log) if log else None)
    typer.echo(f"trained {len(summaries)} run(s) into {library_dir}")


@library_app.command("info")
def library_info(
    library_dir: Path = typer.Option(Path("policy_library"), "--library", help="library folder"),
    as_json: bool = typer.Option(False, "--json", help="print JSON"),
) -> None:
    """Summarise the policy library (policies per zone, variants, weights, seeds, provenance)."""
    from bsel.policies import PolicyLibrary
    from bsel.policies.library import LibraryError

    try:
        library = PolicyLibrary.load(library_dir)
    except LibraryError as exc:
        _fail(str(exc))
    summary = library.summary()
    runs = library.info.get("runs", {})
    summary["commands"] = sorted({str(r.get("command")) for r in runs.values()})
    summary["code_versions"] = sorted({str(r.get("git_commit")) for r in runs.values()})
    if as_json:
        typer.echo(json.dumps(summary, indent=2, default=str))
        return
    typer.echo(f"{library_dir}: {summary['n_policies']} policies in {summary['n_runs']} runs")
    typer.echo(f"  zones ({len(summary['zones'])}): {', '.join(summary['zones'])}")
    typer.echo(f"  variants: {', '.join(summary['variants'])}")
    typer.echo(f"  diversity weights: {', '.join(f'{w:g}' for w in summary['diversity_weights'])}")
    typer.echo(f"  seeds: {', '.join(str(s) for s in summary['seeds'])}")
    for command in summary["commands"]:
        typer.echo(f"  made by: {command}")


@library_app.command("report")
def library_report(
    library_dir: Path = typer.Option(Path("policy_library"), "--library", help="library folder"),
) -> None:
    """Write REPORT.md (learning curves, energy vs the default controller, behaviour spread vs w) with plots."""
    from bsel.policies.report import write_report

    out = write_report(library_dir)
    typer.echo(f"wrote {out}")


@bench_app.command("control-loop")
def bench_control_loop(repeats: int = typer.Option(3, help="runs of each kind; the median is reported")) -> None:
    """January of B_Denver under a callable controller versus the same run with no callback (ratio)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.control_loop import main

    main(repeats)


def main() -> None:  # pragma: no cover - console entry
    app()


if __name__ == "__main__":  # pragma: no cover
    app()
