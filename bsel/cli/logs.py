"""``bsel logs check`` and ``bsel logs generate``: BMS logs against the format, and simulated ones."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from bsel.cli.common import BUILDING_HELP, WEATHER_HELP, command, fail_exc, resolve_building

app = typer.Typer(name="logs", help="Check and generate BMS logs.", no_args_is_help=True)


@command(app, "check")
def logs_check(
    file: Path = typer.Argument(..., help="log CSV"),
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
) -> None:
    """Validate a log CSV against the format and the building's zones; exit status 1 on errors."""
    from bsel.logs import check_logs
    from bsel.logs.generate import sidecar_mismatch

    spec = resolve_building(building, weather)
    table, issues = check_logs(file, zones=spec.load().zone_names)
    problem = sidecar_mismatch(file, spec)
    if problem:
        typer.secho(f"warning: {problem}", fg=typer.colors.YELLOW, err=True)
    if issues:
        typer.secho(f"{file}: {len(issues)} problem(s)", fg=typer.colors.RED, err=True)
        for issue in issues[:50]:
            typer.echo(f"  {issue}", err=True)
        raise typer.Exit(1)
    summary = table.summary()
    typer.echo(json.dumps(summary, indent=2, default=str))


@command(app, "generate")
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
        fail_exc(exc)
    typer.echo(f"wrote {out} ({sidecar['rows']} rows, {len(sidecar['zones'])} zones) and {out.with_suffix('.json')}")
