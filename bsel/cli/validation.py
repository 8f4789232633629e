"""``bsel validate``: a selection simulated against the building's own controller, refined in the model, checked
by the guard (:func:`bsel.workflows.validate.validate_selection`); this module only prints its result."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from bsel.cli.common import (
    BUILDING_HELP,
    COMFORT_HELP,
    LIBRARY_HELP,
    LIBRARY_SET_HELP,
    OBJECTIVE_HELP,
    RAY_HELP,
    WEATHER_HELP,
    WEIGHTS_HELP,
    command,
    fail_exc,
    load_library,
    num,
    objective_of,
    pct,
    resolve_building,
)
from bsel.objective import DEFAULT_OBJECTIVE

app = typer.Typer()


@command(app)
def validate(
    selection: Path = typer.Option(..., "--selection", help="selection.json written by bsel select"),
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    start: str = typer.Option("01-15", "--start", help="first day MM-DD"),
    days: int = typer.Option(14, "--days", help="number of days"),
    rotate: bool = typer.Option(False, "--rotate", help="policy rotation: reselect each month from its simulated logs"),
    objective: str = typer.Option(DEFAULT_OBJECTIVE, "--objective", help=OBJECTIVE_HELP),
    weights: str | None = typer.Option(None, "--weights", help=WEIGHTS_HELP),
    comfort: float | None = typer.Option(None, "--comfort-weight", help=COMFORT_HELP),
    guard: bool = typer.Option(
        True, "--guard/--no-guard", help="hand zones whose policy does not help back to the default controller"
    ),
    workers: int = typer.Option(2, "--workers", help="parallel simulations of the refinement and the guard"),
    refine: bool = typer.Option(
        True,
        "--refine/--no-refine",
        help="refine the pick in the model first: a coordinate search over each zone's default, constant fractions "
        "above its ventilation floor and its picked policy, descending from the lowest-energy start (the pick, "
        "the uniform fractions, the default) and the one with the best objective value (every accepted move "
        "within the comfort and ventilation limits)",
    ),
    refine_budget: int = typer.Option(300, "--refine-budget", help="most simulations the refinement may use"),
    ray_address: str | None = typer.Option(None, "--ray-address", envvar="RAY_ADDRESS", help=RAY_HELP),
    baseline: bool = typer.Option(
        False, "--baseline", help="also simulate the fixed fractions 0.1 ... 1.0 and show the best next to the pick"
    ),
    db: Path = typer.Option(Path("results/bsel.duckdb"), "--db", help="DuckDB results file"),
    library_dir: Path | None = typer.Option(None, "--library", help=LIBRARY_HELP),
    library_set: str = typer.Option("", "--library-set", help=LIBRARY_SET_HELP),
    tolerance: float = typer.Option(0.05, "--tolerance", help="allowed relative rise of discomfort"),
    validation: Path | None = typer.Option(
        None,
        "--validation",
        help="simulate the guarded assignment of this validation report (`bsel validate --out`) instead of the "
        "selection's pick, as it is (no refinement), e.g. over another period with --no-guard",
    ),
    out: Path | None = typer.Option(None, "--out", help="write the validation report (JSON; bsel export uses it)"),
    as_json: bool = typer.Option(False, "--json", help="print the report as one JSON line last"),
) -> None:
    """Simulate the selected assignment and the default controller; print energy and comfort side by side.

    With the guard (on by default), zones whose policy does not help go back to the default controller and the
    guarded assignment is what `bsel export --validation` ships. With --validation, the guarded assignment of
    an earlier validation is simulated instead (a check over another period: the guard chose it on its own).
    """
    from bsel.selection import Selection
    from bsel.store import ResultsStore, StoreError
    from bsel.validation import guarded_assignment
    from bsel.validation.baseline import anchor_offer
    from bsel.workflows.validate import ValidateOptions, validate_selection

    spec = resolve_building(building, weather)
    library = load_library(library_dir, library_set, selection=selection)
    goal = objective_of(objective, weights, comfort)
    options = ValidateOptions(
        start=start,
        days=days,
        objective=goal,
        rotate=rotate,
        guard=guard,
        refine=refine,
        refine_budget=refine_budget,
        tolerance=tolerance,
        workers=workers,
        ray_address=ray_address,
        baseline=baseline,
    )
    try:
        chosen = Selection.from_json(selection)
        if validation is not None:  # the guarded assignment, checked as it is (no refinement)
            chosen.check_building(spec)
            chosen.check_library(library)
            chosen = guarded_assignment(validation, chosen)
        outcome = validate_selection(spec, chosen, library, ResultsStore(db), options, progress=_validation_progress())
    except (FileNotFoundError, KeyError, ValueError, StoreError) as exc:
        fail_exc(exc)
    report = outcome.report
    table = report.summary_table()
    typer.echo(f"{spec.key}, {days} days from {start}{' (rotation)' if rotate else ''}; objective: {goal.describe()}")
    guarded = report.guarded
    head = f"{'kpi':<24}{'default':>12}{'selected':>12}{'change':>9}"
    typer.echo(head + (f"{'guarded':>12}{'change':>9}" if guarded else ""))
    for row in table.itertuples():
        line = f"{row.kpi:<24}{num(row.default):>12}{num(row.selected):>12}{pct(row.change):>9}"
        if guarded:
            g = guarded.kpis.get(row.kpi)
            d = row.default
            rel = (g - d) / abs(d) if g is not None and d else None
            line += f"{num(g):>12}{pct(rel):>9}"
        typer.echo(line)
    typer.echo(f"verdict (selected): {report.verdict.get('summary', report.verdict)}")
    refined = report.refined
    if refined is not None:
        d_energy = report.default["objective_energy"]
        r_change = (refined.kpis["objective_energy"] - d_energy) / abs(d_energy)
        typer.echo(
            f"refinement ({refined.runs} of {refined.budget} runs, {refined.sweeps} sweep(s), "
            f"{'converged' if refined.converged else 'budget spent'}, {refined.wall_s:.0f} s): from {refined.start}, "
            f"{len(refined.moves)} move(s), {pct(r_change)} {goal.name} energy, discomfort "
            f"{refined.kpis['discomfort_kh']:.2f} K*h (limit {refined.discomfort_limit_kh:.2f})"
        )
    if guarded:
        typer.echo(f"guard ({guarded.runs} extra runs, {guarded.wall_s:.0f} s): {guarded.verdict.get('summary')}")
        for z, why in guarded.reverted.items():
            typer.echo(f"  reverted {z}: {why}")
        for z, note in guarded.notes.items():
            typer.echo(f"  note {z}: {note}")
    reference = outcome.baseline
    if reference is not None:
        if reference.best is None:
            typer.echo("reference: no fixed fraction beats the default controller over this period")
        else:
            b = reference.fixed[reference.best]
            typer.echo(
                f"reference: a fixed fraction of {reference.best:.1f} in every zone: {pct(b['energy_change'])} "
                f"{goal.name} energy, discomfort {b['discomfort_kh']:.2f} K*h"
            )
            shipped = {"selected": dict(report.selected), **({"guarded": dict(guarded.kpis)} if guarded else {})}
            offer = anchor_offer({**shipped, "best fixed fraction": {"fraction": reference.best, **b}})
            if offer is not None:
                typer.echo(f"hint: {offer[1]} (bsel select LOGS -b {spec.key} --anchor {offer[0]:g})")
    typer.echo(f"stored in {db} (group {report.group_id})")
    data = outcome.to_dict()
    if out is not None:
        Path(out).write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")
        typer.echo(f"wrote {out}")
    if as_json:
        typer.echo(json.dumps(data, allow_nan=False))


def _validation_progress():
    """A progress printer for ``bsel validate`` (stderr): the refinement's runs as they finish."""
    from bsel.workflows.validate import BASELINE_PHASE

    seen = {"phase": None}

    def progress(phase: str, step: int, total: int) -> None:
        if phase == BASELINE_PHASE:  # the reference reports nothing here (as before the workflow layer)
            return
        if phase == "refinement":
            typer.echo(f"  refinement: {step}/{total} runs", err=True)
        elif phase != seen["phase"]:
            typer.echo(f"  {phase} ...", err=True)
        seen["phase"] = phase

    return progress
