"""``bsel energy-check`` and ``bsel baseline``: the building's own controller against EnergyPlus's end-use table,
and the references a pick is judged against (:mod:`bsel.workflows.baseline`)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from bsel.cli.common import (
    BUILDING_HELP,
    COMFORT_HELP,
    OBJECTIVE_HELP,
    RAY_HELP,
    WEATHER_HELP,
    WEIGHTS_HELP,
    command,
    fail_exc,
    objective_of,
    parse_floats,
    pct,
    resolve_building,
)
from bsel.objective import DEFAULT_OBJECTIVE

app = typer.Typer()


@command(app, "energy-check")
def energy_check(
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    start: str = typer.Option("01-01", "--start", help="first day MM-DD"),
    days: int = typer.Option(31, "--days", help="number of days"),
    as_json: bool = typer.Option(False, "--json", help="print the comparison as one JSON line last"),
) -> None:
    """Simulate the building's own controller and compare bsel's HVAC energy with EnergyPlus's end-use table."""
    from bsel.sim import PatchOptions, SimulationError, build_runner
    from bsel.sim.reports import read_end_use_table

    spec = resolve_building(building, weather)
    try:
        runner = build_runner(spec, PatchOptions(start=start, days=days, end_use_report=True))
        runner.keep_output = True
        result = runner.run()
        table = read_end_use_table(result.out_dir)
    except (ValueError, FileNotFoundError, SimulationError) as exc:
        fail_exc(exc)
    reference = sum(table.values())
    k = result.kpis
    typer.echo(f"{spec.key}, {days} days from {start}, default controller")
    typer.echo(f"{'end use':<16}{'bsel kWh':>12}{'EnergyPlus kWh':>16}")
    rows = {}
    from bsel.energy import END_USES

    for e in END_USES:
        mine = sum(v for n, v in result.meters.items() if n.startswith(e.meter_prefix + ":"))
        ref = sum(v for (key, _g), v in table.items() if key == e.key)
        rows[e.key] = {"bsel_kwh": mine, "energyplus_kwh": ref}
        typer.echo(f"{e.label:<16}{mine:>12.1f}{ref:>16.1f}")
    change = (k.total_kwh - reference) / reference if reference else None
    typer.echo(f"{'HVAC total':<16}{k.total_kwh:>12.1f}{reference:>16.1f}   {pct(change)}")
    typer.echo(f"meters in the model: {', '.join(result.meters_present)}")
    if as_json:
        out = {"building": spec.key, "start": start, "days": days, "total_kwh": k.total_kwh}
        out.update({"energyplus_total_kwh": reference, "relative_difference": change, "end_uses": rows})
        typer.echo(json.dumps(out))


@command(app)
def baseline(
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    start: str = typer.Option("01-01", "--start", help="first day MM-DD"),
    days: int = typer.Option(31, "--days", help="number of days"),
    objective: str = typer.Option(DEFAULT_OBJECTIVE, "--objective", help=OBJECTIVE_HELP),
    weights: str | None = typer.Option(None, "--weights", help=WEIGHTS_HELP),
    comfort: float | None = typer.Option(None, "--comfort-weight", help=COMFORT_HELP),
    fractions: str = typer.Option("0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1.0", "--fractions", help="grid of fractions"),
    tolerance: float = typer.Option(0.05, "--tolerance", help="allowed relative rise of discomfort"),
    workers: int = typer.Option(2, "--workers", help="parallel simulations"),
    per_zone: bool = typer.Option(
        False,
        "--per-zone",
        help="the per-zone reference instead: a coordinate search of constant fractions per zone (0.1 0.2 0.3 0.4 "
        "0.5 0.7 above each zone's ventilation floor), started from the best uniform one; the last line is JSON",
    ),
    max_runs: int = typer.Option(300, "--max-runs", help="run budget of --per-zone"),
    db: Path | None = typer.Option(None, "--db", help="record every run of --per-zone in this DuckDB file"),
    ray_address: str | None = typer.Option(None, "--ray-address", envvar="RAY_ADDRESS", help=RAY_HELP),
    as_json: bool = typer.Option(False, "--json", help="print the report as one JSON line last"),
) -> None:
    """The same fixed minimum fraction in every zone over a grid, next to the default controller: the reference a
    pick must be compared with. The last line is JSON with each value's KPIs and the best one."""
    from bsel.workflows.baseline import uniform_baseline

    spec = resolve_building(building, weather)
    goal = objective_of(objective, weights, comfort)
    if per_zone:
        _per_zone(spec, start, days, goal, tolerance, workers, max_runs, db, ray_address)
        return
    try:
        grid = parse_floats(fractions, "--fractions")
        report = uniform_baseline(
            spec, start, days, goal, fractions=grid, tolerance=tolerance, workers=workers, ray_address=ray_address
        )
    except ValueError as exc:
        fail_exc(exc)
    d = report.default
    typer.echo(f"{spec.key}, {days} days from {start}; objective: {goal.describe()}")
    typer.echo(
        f"{'control':<10}{'objective':>12}{'total kWh':>12}{'electric':>11}{'gas':>11}{'discomfort K*h':>16}  verdict"
    )
    typer.echo(
        f"{'default':<10}{d['objective_energy']:>12.1f}{d['total_kwh']:>12.1f}{d['hvac_electricity_kwh']:>11.1f}"
        f"{d['gas_kwh']:>11.1f}{d['discomfort_kh']:>16.2f}"
    )
    for f, k in report.fixed.items():
        mark = "improvement" if k["improvement"] else ""
        typer.echo(
            f"{f:<10.2f}{k['objective_energy']:>12.1f}{k['total_kwh']:>12.1f}{k['hvac_electricity_kwh']:>11.1f}"
            f"{k['gas_kwh']:>11.1f}{k['discomfort_kh']:>16.2f}  {pct(k['energy_change'])} {mark}"
        )
    if report.best is None:
        typer.echo("best fixed fraction: none beats the default controller")
    else:
        b = report.fixed[report.best]
        typer.echo(f"best fixed fraction: {report.best:.2f} ({pct(b['energy_change'])} objective energy)")
    if as_json:
        typer.echo(json.dumps(report.to_dict(), allow_nan=False))


def _per_zone(spec, start, days, goal, tolerance, workers, max_runs, db, ray_address) -> None:
    """``bsel baseline --per-zone``: the search (:func:`bsel.workflows.baseline.per_zone_baseline`), a per-zone
    table and the JSON line."""
    from bsel.workflows.baseline import per_zone_baseline

    store = None
    if db is not None:
        from bsel.store import ResultsStore

        store = ResultsStore(db)
    try:
        ref = per_zone_baseline(
            spec,
            start,
            days,
            goal,
            tolerance=tolerance,
            workers=workers,
            max_runs=max_runs,
            store=store,
            ray_address=ray_address,
            progress=lambda r, b, what: typer.echo(f"  {r}/{b} runs: {what}", err=True),
        )
    except ValueError as exc:
        fail_exc(exc)
    result, default, k = ref.result, ref.default, ref.result.kpis
    typer.echo(f"{spec.key}, {days} days from {start}; objective: {goal.describe()}")
    typer.echo(f"{'zone':<34}{'floor':>8}  per-zone constant")
    for z, pid in result.assignment.items():
        floor = ref.floors.get(z)
        typer.echo(f"{z:<34}{('sched.' if floor is None else f'{floor:.3f}'):>8}  {pid or 'default (the floor)'}")
    typer.echo(
        f"default: {default['objective_energy']:.1f} {goal.unit}, discomfort {default['discomfort_kh']:.2f} K*h; "
        f"per-zone constants: {k['objective_energy']:.1f} ({pct(ref.energy_change)}), discomfort "
        f"{k['discomfort_kh']:.2f} K*h (limit {result.discomfort_limit_kh:.2f}); start {result.start}; "
        f"{result.runs} runs, {result.sweeps} sweep(s), {'converged' if result.converged else 'budget spent'}, "
        f"{ref.wall_s:.0f} s"
    )
    typer.echo(json.dumps(ref.to_dict(), allow_nan=False))
