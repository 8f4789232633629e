"""The ``bsel`` command line (typer). Each command builds a config and calls the library; no algorithm lives here."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import typer

from bsel.buildings import BUILDING_KEYS, get_building
from bsel.errors import BselError, exit_code
from bsel.policies.library import DEFAULT_LIBRARY_DIR

app = typer.Typer(help="Policy selection for transfer learning in building control.", no_args_is_help=True)
logs_app = typer.Typer(help="Check and generate BMS logs.", no_args_is_help=True)
bench_app = typer.Typer(help="Benchmarks printing figures (last line: one JSON object).", no_args_is_help=True)
app.add_typer(logs_app, name="logs")
library_app = typer.Typer(help="Train, inspect and report on the policy library.", no_args_is_help=True)
app.add_typer(bench_app, name="bench")
app.add_typer(library_app, name="library")
experiments_app = typer.Typer(help="Regenerate the thesis experiments (docs/RESULTS.md).", no_args_is_help=True)
app.add_typer(experiments_app, name="experiments")

BUILDING_HELP = f"bundled building ({', '.join(BUILDING_KEYS)}) or a model path (.idf/.epJSON) with --weather"
WEATHER_HELP = "EPW weather file (needed with a model path; overrides a bundled building's weather)"
OBJECTIVE_HELP = (
    "what to minimise: site (every HVAC carrier 1 kWh/kWh, plus comfort; the default), source, cost, carbon "
    "(see --weights), or the thesis rewards heating (reheat only) and heating+cooling"
)
WEIGHTS_HELP = "carrier weights, e.g. electricity=0.3,natural_gas=0.08 (per kWh; cost and carbon need every carrier)"
COMFORT_HELP = "kWh-equivalent per K*h of zone discomfort (default 20 for the whole-building objectives)"
RAY_HELP = "address of an existing Ray cluster to run the simulations on (also RAY_ADDRESS; default: local processes)"


FOLDER_HELP = "library folder (default: the thesis set, policy_library; the site set is policy_library/site)"
LIBRARY_HELP = "library folder (default: the set(s) of --library-set)"
STUDY_SET_HELP = "library set(s), comma-separated: heating (the thesis set; the default), site, or all"
LIBRARY_SET_HELP = (
    "library set(s), comma-separated: heating (the thesis set), site, or all (default: the set of the "
    "objective; for a selection file, the sets it was made from)"
)


def _fail(message: str, code: int = 1) -> None:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code)


def _parse_floats(text: str, option: str) -> tuple[float, ...]:
    """A comma-separated list of numbers given to ``option``; a clear error names the item that is not one."""
    values = []
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        try:
            values.append(float(item))
        except ValueError:
            _fail(f"{option}: {item!r} is not a number (expected comma-separated numbers such as 0.1,0.3)", 2)
    return tuple(values)


def _fail_exc(exc: BaseException) -> None:
    """``_fail`` with an exception's message and its class's exit code (2, bad input, for plain ``ValueError``,
    ``KeyError`` and missing files)."""
    message = exc.args[0] if isinstance(exc, KeyError) and not isinstance(exc, BselError) and exc.args else str(exc)
    _fail(str(message), exit_code(exc) if isinstance(exc, BselError) else 2)


def _command(typer_app: typer.Typer, *args, **kwargs):
    """``typer_app.command(...)`` whose function reports every :class:`bsel.errors.BselError` as one ``error:``
    line and the exit code of its class (:func:`bsel.errors.exit_code`), never as a traceback."""

    def register(fn):
        @functools.wraps(fn)
        def run(*a, **k):
            try:
                return fn(*a, **k)
            except BselError as exc:
                _fail(str(exc), exit_code(exc))

        return typer_app.command(*args, **kwargs)(run)

    return register


def resolve_building(building: str, weather: Path | None):
    """The building spec, with its model loaded once (a file that is not a usable EnergyPlus model is reported
    here, the same way by every command)."""
    try:
        spec = get_building(building, weather)
        spec.load()
    except (KeyError, FileNotFoundError, ValueError) as exc:
        _fail_exc(exc)
    return spec


@_command(app)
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


@_command(logs_app, "check")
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


@_command(logs_app, "generate")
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
        _fail_exc(exc)
    typer.echo(f"wrote {out} ({sidecar['rows']} rows, {len(sidecar['zones'])} zones) and {out.with_suffix('.json')}")


@_command(library_app, "train")
def library_train(
    episodes: int = typer.Option(50, help="training episodes (months) per run"),
    seeds: int = typer.Option(2, help="number of seeds (0..N-1)"),
    variants: str = typer.Option("base,blinds,nolunch,both", help="comma-separated environment variants"),
    weights: str = typer.Option("0,0.1,1,10", help="comma-separated diversity weights"),
    workers: int = typer.Option(0, help="parallel runs (0: one per core)"),
    library_dir: Path = typer.Option(DEFAULT_LIBRARY_DIR, "--library", help=FOLDER_HELP),
    building: str = typer.Option("A", "--building", "-b", help="source building"),
    start: str = typer.Option("01-01", help="episode start MM-DD"),
    days: int = typer.Option(31, help="episode length in days"),
    log: Path | None = typer.Option(None, help="append per-episode progress lines to this file"),
    diversity_through_std: bool = typer.Option(
        False, help="let the diversity term also narrow/widen the Gaussian (default: it moves the mean only)"
    ),
    extend: bool = typer.Option(
        False, help="train runs already in the library with fewer episodes on, from their saved policies"
    ),
    objective: str = typer.Option(
        "heating", "--objective", help="what the policies are trained for (" + OBJECTIVE_HELP + ")"
    ),
    learning_rate: float = typer.Option(1e-3, "--learning-rate", help="PPO learning rate"),
    gamma: float = typer.Option(
        0.99, "--gamma", help="discount per 15-minute step (0.99: about a day ahead; 0.9: about 2.5 hours)"
    ),
    log_std_init: float = typer.Option(-0.5, "--log-std-init", help="initial log-std of the Gaussian policy"),
    init_action: float = typer.Option(0.3, "--init-action", help="initial mean action (minimum fraction)"),
    init_actions: str = typer.Option(
        "",
        "--init-actions",
        help="comma-separated initial mean actions, one per seed position (cycled); overrides --init-action",
    ),
    start_margin: float = typer.Option(
        0.0,
        "--start-margin",
        help="clip map: a run starting on a bound puts its mean this many initial standard deviations past it "
        "(its deterministic policy is the bound until learning moves it; 0: the mean on the bound)",
    ),
    reward_scale: float = typer.Option(1.0, "--reward-scale", help="factor applied to the zone rewards"),
    n_steps: int = typer.Option(1024, "--n-steps", help="PPO transitions per zone between updates"),
    n_epochs: int = typer.Option(5, "--n-epochs", help="PPO passes over each rollout"),
    batch_size: int = typer.Option(256, "--batch-size", help="PPO minibatch size per zone"),
    credit: str = typer.Option("zone", "--credit", help="zone: own share of the objective; building: shared"),
    action_map: str = typer.Option(
        "sigmoid",
        "--action-map",
        help="sigmoid: the Gaussian squashed into the range (the thesis set); clip: clipped on the rescaled box "
        "(stable-baselines3's set-up; a policy can sit on a bound)",
    ),
    seed_offset: int = typer.Option(0, "--seed-offset", help="first seed"),
    ray_address: str | None = typer.Option(
        None, "--ray-address", help="run the training runs on this Ray cluster (default: a local Ray of --workers)"
    ),
) -> None:
    """Train the diverse library (resumes: runs already in the manifest are skipped, or extended with --extend);
    with several workers or a Ray address the runs are Ray tasks."""
    import os

    from bsel.policies.train import TrainConfig, train_library

    try:
        config = TrainConfig(
            building=building,
            start=start,
            days=days,
            episodes=episodes,
            variants=tuple(v.strip() for v in variants.split(",") if v.strip()),
            weights=_parse_floats(weights, "--weights"),
            seeds=tuple(range(seed_offset, seed_offset + seeds)),
            workers=workers or max(1, os.cpu_count() or 1),
            library_dir=str(library_dir),
            diversity_through_std=diversity_through_std,
            extend=extend,
            objective=objective,
            learning_rate=learning_rate,
            gamma=gamma,
            log_std_init=log_std_init,
            init_action=init_action,
            init_actions=_parse_floats(init_actions, "--init-actions"),
            start_margin=start_margin,
            reward_scale=reward_scale,
            n_steps=n_steps,
            n_epochs=n_epochs,
            batch_size=batch_size,
            credit=credit,
            action_map=action_map,
        )
    except ValueError as exc:
        _fail_exc(exc)
    summaries = train_library(config, log_path=str(log) if log else None, ray_address=ray_address)
    typer.echo(f"trained {len(summaries)} run(s) into {library_dir}")


def _load_library(
    library_dir: Path | None, library_set: str = "", objective: str = "site", selection: Path | None = None
):
    """The library of ``--library DIR`` or of ``--library-set`` (default: the set trained for ``objective``, or
    the sets the ``selection`` file records)."""
    from bsel.policies import PolicyLibrary
    from bsel.policies.library import LibraryError
    from bsel.policies.sets import load_library_sets, parse_library_sets, sets_of_record

    if library_dir is not None and library_set:
        _fail("give --library or --library-set, not both", 2)
    try:
        if library_dir is not None:
            return PolicyLibrary.load(library_dir)
        if not library_set and selection is not None:
            names = sets_of_record(_selection_library_record(selection))
        else:
            names = parse_library_sets(library_set, objective)
        return load_library_sets(names)
    except (LibraryError, ValueError) as exc:
        _fail_exc(exc)


def _selection_library_record(path: Path) -> dict:
    """The ``library`` record of a selection file ({} when the file cannot be read: its command reports that)."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8")).get("library") or {}
    except (OSError, ValueError, AttributeError):
        return {}


def _load_logs(files: list[Path], spec):
    from bsel.logs import LogTable, LogValidationError, load_logs
    from bsel.logs.generate import sidecar_mismatch

    zones = spec.load().zone_names
    try:
        tables = [load_logs(f, zones=zones) for f in files]
    except (LogValidationError, FileNotFoundError) as exc:
        _fail_exc(exc)
    for f in files:
        problem = sidecar_mismatch(f, spec)
        if problem:
            typer.secho(f"warning: {problem}", fg=typer.colors.YELLOW, err=True)
    return tables[0] if len(tables) == 1 else LogTable.concat(tables)


def _selection_config(**kw):
    from bsel.selection import SelectionConfig

    try:
        return SelectionConfig(**{k: v for k, v in kw.items() if v is not None})
    except (TypeError, ValueError) as exc:
        _fail_exc(exc)


def _objective(name: str, weights: str | None = None, comfort: float | None = None):
    from bsel.objective import get_objective

    parsed = {}
    for item in (weights or "").split(","):
        if not item.strip():
            continue
        key, _, value = item.partition("=")
        if not _:
            _fail(f"--weights: expected carrier=value pairs separated by commas, got {item!r}")
        parsed[key.strip()] = value.strip()
    try:
        return get_objective(name, weights=parsed or None, comfort_weight=comfort)
    except ValueError as exc:
        _fail_exc(exc)


@_command(app)
def rank(
    logs: list[Path] = typer.Argument(..., help="log CSV file(s) of the target building"),
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    method: str = typer.Option("gk", "--method", "-m", help="ipw, snipw, gk, gn or snip"),
    reward: str = typer.Option("site", "--objective", "--reward", help=OBJECTIVE_HELP),
    zone: list[str] | None = typer.Option(None, "--zone", help="only these zones (repeatable)"),
    top: int = typer.Option(5, "--top", help="policies shown per zone"),
    seed: int = typer.Option(0, "--seed"),
    library_dir: Path | None = typer.Option(None, "--library", help=LIBRARY_HELP),
    library_set: str = typer.Option("", "--library-set", help=LIBRARY_SET_HELP),
    out: Path | None = typer.Option(None, "--out", help="write the full ranking as CSV"),
) -> None:
    """Rank the whole library for every zone of the logs with one OPE method."""
    from bsel.selection import rank_all

    spec = resolve_building(building, weather)
    table = _load_logs(logs, spec)
    library = _load_library(library_dir, library_set, objective=reward)
    config = _selection_config(reward=reward, seed=seed)
    try:
        ranking = rank_all(library, table, method, config, zones=zone or None)
    except (KeyError, ValueError) as exc:
        _fail_exc(exc)
    if out:
        ranking.to_csv(out, index=False)
    for z, group in ranking.groupby("zone", sort=False):
        typer.secho(f"{z} ({method}, reward {reward}; rows used {int(group['rows_used'].iloc[0])})", bold=True)
        for row in group.head(top).itertuples():
            typer.echo(f"  {row.rank:>4.0f}. {row.policy_id:<28} score {row.score: .5g}  ess {row.ess:.1f}")


def _anchor_value(text: str | None, spec, table, objective: str) -> float | None:
    """The anchor of ``bsel select --anchor``: a fraction as given, or for ``best`` the best fixed fraction of the
    building's own simulation over the logged period (``None`` when no fixed fraction beats its controller)."""
    if text is None:
        return None
    if text.strip().lower() != "best":
        try:
            return float(text)
        except ValueError:
            _fail(f"--anchor: give a minimum fraction (0.1 ... 1) or 'best', not {text!r}", 2)
    import math

    from bsel.sim import SimulationError
    from bsel.validation.baseline import fixed_fraction_baseline

    start, days = table.start.strftime("%m-%d"), max(1, math.ceil(table.days))
    period = f"{days} days from {start} (the logged period)"
    try:
        report = fixed_fraction_baseline(spec, start, days, objective=objective, workers=2)
    except (ValueError, SimulationError) as exc:
        _fail_exc(exc)
    if report.best is None:
        typer.echo(f"anchor: no fixed fraction beats the building's controller over {period}; the two OPE steps pick")
        return None
    change = report.fixed[report.best]["energy_change"]
    typer.echo(f"anchor: the best fixed fraction over {period} is {report.best:g} ({_pct(change)} {objective} energy)")
    return float(report.best)


@_command(app)
def select(
    logs: list[Path] = typer.Argument(..., help="log CSV file(s) of the target building"),
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    step3: str = typer.Option("gk", "--step3", help="method ranking the clusters"),
    step5: str = typer.Option(
        "auto",
        "--step5",
        help="method ranking the top cluster's members; auto: per zone, SNIPW on logs that explore, else SNIP*",
    ),
    reward: str = typer.Option("site", "--objective", "--reward", help=OBJECTIVE_HELP),
    k: int = typer.Option(5, "--k", help="top-k kept per zone"),
    clusters: int | None = typer.Option(None, "--clusters", help="number of clusters (default: elbow)"),
    seed: int = typer.Option(0, "--seed"),
    anchor: str | None = typer.Option(
        None,
        "--anchor",
        help="pick, in every zone, the library policy that acts most like this fixed minimum fraction on the "
        "logged steps instead of the two OPE steps: a fraction (the best of `bsel baseline`), or 'best' to "
        "simulate the fixed fractions over the logged period first and anchor at the best (none: no anchor)",
    ),
    zone: list[str] | None = typer.Option(None, "--zone", help="only these zones (repeatable)"),
    library_dir: Path | None = typer.Option(None, "--library", help=LIBRARY_HELP),
    library_set: str = typer.Option("", "--library-set", help=LIBRARY_SET_HELP),
    out: Path = typer.Option(Path("selection.json"), "--out", help="selection file to write"),
) -> None:
    """Cluster the library and select a policy per zone (two-step selection); writes selection.json."""
    from bsel.selection import select as run_select

    spec = resolve_building(building, weather)
    table = _load_logs(logs, spec)
    library = _load_library(library_dir, library_set, objective=reward)
    anchor_value = _anchor_value(anchor, spec, table, reward)
    config = _selection_config(
        step3_method=step3,
        step5_method=step5,
        reward=reward,
        top_k=k,
        k_clusters=clusters,
        seed=seed,
        anchor=anchor_value,
    )
    try:
        selection = run_select(
            library, table, config, zones=zone or None, building=spec.key, fingerprint=spec.fingerprint
        )
    except (KeyError, ValueError) as exc:
        _fail_exc(exc)
    selection.to_json(out)
    weak = []
    for z, sel in selection.zones.items():
        best = sel.top_k[0] if sel.top_k else None
        if best is None:
            score = "score -"
        elif anchor_value is not None:
            score = f"acts {-best.score:.4f} from {anchor_value:g}"
        else:
            score = f"score {best.score:.5g}"
        evidence = sel.diagnostics.get("evidence", "-")
        typer.echo(f"{z:<34} -> {sel.policy_id:<28} cluster {sel.cluster}/{sel.n_clusters}  {score}  {evidence}")
        if evidence == "weak":
            weak.append(z)
            for reason in sel.diagnostics.get("evidence_reasons", []):
                typer.echo(f"    weak evidence: {reason}")
    if weak:
        from bsel.selection.two_step import EXPLORATION_ADVICE

        typer.echo(
            f"{len(weak)} of {len(selection.zones)} zones have weak evidence: {EXPLORATION_ADVICE} "
            "(for a simulated building: bsel logs generate B --explore 0.1 ...)"
        )
    typer.echo(f"wrote {out}")


@_command(app)
def export(
    selection: Path = typer.Argument(..., help="selection.json written by bsel select"),
    out: Path = typer.Option(Path("policies.zip"), "--out", help="zip to write"),
    validation: Path | None = typer.Option(None, "--validation", help="validation report (bsel validate --out)"),
    unvalidated: bool = typer.Option(False, "--unvalidated", help="export without validation (the manifest says so)"),
    library_dir: Path | None = typer.Option(None, "--library", help=LIBRARY_HELP),
    library_set: str = typer.Option("", "--library-set", help=LIBRARY_SET_HELP),
) -> None:
    """Export the selected zone policies as ONNX models with a manifest (runs with onnxruntime alone).

    With --validation (the report of `bsel validate --out`), the guarded assignment is exported: zones the guard
    handed back stay with the building's own controller. Without it, --unvalidated must confirm the export.
    """
    from bsel.selection import export_selection

    library = _load_library(library_dir, library_set, selection=selection)
    report = None
    if validation is not None:
        try:
            report = json.loads(validation.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            _fail(f"{validation}: cannot read the validation report ({exc})")
    try:
        path = export_selection(selection, library, out, validation=report, allow_unvalidated=unvalidated)
    except (FileNotFoundError, KeyError, ValueError) as exc:
        _fail_exc(exc)
    typer.echo(f"wrote {path}")


@_command(app)
def validate(
    selection: Path = typer.Option(..., "--selection", help="selection.json written by bsel select"),
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    start: str = typer.Option("01-15", "--start", help="first day MM-DD"),
    days: int = typer.Option(14, "--days", help="number of days"),
    rotate: bool = typer.Option(False, "--rotate", help="policy rotation: reselect each month from its simulated logs"),
    objective: str = typer.Option("site", "--objective", help=OBJECTIVE_HELP),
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
    from bsel.validation import validate as run_validate

    spec = resolve_building(building, weather)
    library = _load_library(library_dir, library_set, selection=selection)
    goal = _objective(objective, weights, comfort)
    try:
        chosen = Selection.from_json(selection)
        if validation is not None:
            chosen.check_building(spec)
            chosen.check_library(library)
            chosen = guarded_assignment(validation, chosen)
        store = ResultsStore(db)
        report = run_validate(
            spec,
            chosen,
            library,
            start=start,
            days=days,
            store=store,
            rotate=rotate,
            tolerance=tolerance,
            objective=goal,
            guard=guard and not rotate,
            guard_workers=workers,
            refine=refine and not rotate and validation is None,  # --validation checks an assignment as it is
            refine_budget=refine_budget,
            ray_address=ray_address,
            progress=_validation_progress(),
        )
    except (FileNotFoundError, KeyError, ValueError, StoreError) as exc:
        _fail_exc(exc)
    table = report.summary_table()
    typer.echo(f"{spec.key}, {days} days from {start}{' (rotation)' if rotate else ''}; objective: {goal.describe()}")
    guarded = report.guarded
    head = f"{'kpi':<24}{'default':>12}{'selected':>12}{'change':>9}"
    typer.echo(head + (f"{'guarded':>12}{'change':>9}" if guarded else ""))
    for row in table.itertuples():
        line = f"{row.kpi:<24}{_num(row.default):>12}{_num(row.selected):>12}{_pct(row.change):>9}"
        if guarded:
            g = guarded.kpis.get(row.kpi)
            d = row.default
            rel = (g - d) / abs(d) if g is not None and d else None
            line += f"{_num(g):>12}{_pct(rel):>9}"
        typer.echo(line)
    typer.echo(f"verdict (selected): {report.verdict.get('summary', report.verdict)}")
    refined = report.refined
    if refined is not None:
        d_energy = report.default["objective_energy"]
        r_change = (refined.kpis["objective_energy"] - d_energy) / abs(d_energy)
        typer.echo(
            f"refinement ({refined.runs} of {refined.budget} runs, {refined.sweeps} sweep(s), "
            f"{'converged' if refined.converged else 'budget spent'}, {refined.wall_s:.0f} s): from {refined.start}, "
            f"{len(refined.moves)} move(s), {_pct(r_change)} {goal.name} energy, discomfort "
            f"{refined.kpis['discomfort_kh']:.2f} K*h (limit {refined.discomfort_limit_kh:.2f})"
        )
    if guarded:
        typer.echo(f"guard ({guarded.runs} extra runs, {guarded.wall_s:.0f} s): {guarded.verdict.get('summary')}")
        for z, why in guarded.reverted.items():
            typer.echo(f"  reverted {z}: {why}")
        for z, note in guarded.notes.items():
            typer.echo(f"  note {z}: {note}")
    reference = None
    if baseline:
        from bsel.validation.baseline import anchor_offer, fixed_fraction_baseline

        reference = fixed_fraction_baseline(
            spec, start, days, objective=goal, tolerance=tolerance, workers=workers, ray_address=ray_address
        )
        if reference.best is None:
            typer.echo("reference: no fixed fraction beats the default controller over this period")
        else:
            b = reference.fixed[reference.best]
            typer.echo(
                f"reference: a fixed fraction of {reference.best:.1f} in every zone: {_pct(b['energy_change'])} "
                f"{goal.name} energy, discomfort {b['discomfort_kh']:.2f} K*h"
            )
            shipped = {"selected": dict(report.selected), **({"guarded": dict(guarded.kpis)} if guarded else {})}
            offer = anchor_offer({**shipped, "best fixed fraction": {"fraction": reference.best, **b}})
            if offer is not None:
                typer.echo(f"hint: {offer[1]} (bsel select LOGS -b {spec.key} --anchor {offer[0]:g})")
    typer.echo(f"stored in {db} (group {report.group_id})")
    data = report.to_dict()
    if reference is not None:
        data["baseline"] = reference.to_dict()
    if out is not None:
        Path(out).write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")
        typer.echo(f"wrote {out}")
    if as_json:
        typer.echo(json.dumps(data, allow_nan=False))


def _validation_progress():
    """A progress printer for ``bsel validate`` (stderr): the refinement's runs as they finish."""
    seen = {"phase": None}

    def progress(phase: str, step: int, total: int) -> None:
        if phase == "refinement":
            typer.echo(f"  refinement: {step}/{total} runs", err=True)
        elif phase != seen["phase"]:
            typer.echo(f"  {phase} ...", err=True)
        seen["phase"] = phase

    return progress


def _num(x) -> str:
    return "-" if x is None or x != x else f"{x:.2f}"


def _pct(x) -> str:
    return "-" if x is None or x != x else f"{100 * x:+.1f}%"


@_command(app)
def finetune(
    selection: Path = typer.Argument(..., help="selection.json (bsel select), or the guarded one from validation"),
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    episodes: int = typer.Option(10, "--episodes", help="training episodes"),
    start: str = typer.Option("01-01", "--start", help="first day of the episode MM-DD"),
    days: int = typer.Option(31, "--days", help="episode length in days"),
    objective: str = typer.Option("site", "--objective", help=OBJECTIVE_HELP),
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
    import pandas as pd

    from bsel.policies.finetune import (
        CLONING_METHODS,
        METHODS,
        PER_ZONE_METHODS,
        FinetuneConfig,
        finetune_task,
        finetuned_selection,
        store_evaluations,
    )
    from bsel.policies.finetune import finetune as run_finetune
    from bsel.provenance import command_line
    from bsel.selection import Selection
    from bsel.store import ResultsStore

    chosen = ["marl"] if scratch else list(dict.fromkeys(methods))
    unknown = [m for m in chosen if m not in METHODS]
    if unknown:
        _fail(f"--method: unknown method(s) {', '.join(unknown)}; expected one of {', '.join(METHODS)}", 2)
    spec = resolve_building(building, weather)
    library = _load_library(library_dir, library_set, selection=selection)
    sel = Selection.from_json(selection)
    sel.check_building(spec)
    sel.check_library(library)
    assignment = sel.assignment()
    if validation is not None:
        from bsel.validation import guarded_assignment

        try:
            guarded = guarded_assignment(validation, sel)
        except ValueError as exc:
            _fail_exc(exc)
        fixed = guarded.fixed()
        if fixed:  # a refined zone holding a constant has no policy to train: it keeps the building's controller
            typer.echo(
                f"zones holding a constant fraction run the building's controller while training: {sorted(fixed)}"
            )
        assignment = {z: (None if z in fixed else p) for z, p in guarded.assignment().items()}
    log_table = _load_logs(logs, spec) if logs else None
    if log_table is None and any(m in CLONING_METHODS for m in chosen):
        _fail("--logs: the cloning methods (ws-ma, ws-sa) need the building's logs", 2)
    store = ResultsStore(db)
    zone_names = spec.load().zone_names
    try:
        runs = [
            (
                FinetuneConfig(
                    start=start,
                    days=days,
                    episodes=episodes,
                    objective=objective,
                    seed=seed,
                    method=method,
                    gamma=gamma,
                ),
                out / f"{method}_s{seed}",
            )
            for method in chosen
            for seed in range(seeds)
        ]
    except ValueError as exc:
        _fail_exc(exc)
    curves: dict[Path, pd.DataFrame] = {}
    if workers > 1 or ray_address:  # one run per worker process; the store is written here, from their records
        from bsel.parallel import execute

        library_folders = library.folders if any(c.method == "transfer" for c, _ in runs) else None
        items = [(spec, assignment, library_folders, c, f, log_table, command_line()) for c, f in runs]
        for item, (rows, evaluations) in execute(
            finetune_task, items, workers=workers, ray_address=ray_address, desc="fine-tuning runs"
        ):
            store_evaluations(store, spec.key, item[3], assignment, item[4].name, evaluations)
            curves[item[4]] = pd.DataFrame(rows)
    else:
        for config, folder in runs:
            curves[folder] = run_finetune(
                spec, assignment, library, config, folder, logs=log_table, store=store, command=command_line()
            )
    for config, folder in runs:
        curve = curves[folder]
        if config.method in PER_ZONE_METHODS:
            finetuned_selection(sel, assignment, folder, zone_names).to_json(folder / "selection.json")
        first, last = curve.iloc[0], curve.iloc[-1]
        joint = "" if config.method in PER_ZONE_METHODS else " (one agent for all zones: not exportable per zone)"
        typer.echo(
            f"{config.method} seed {config.seed}: objective energy {first['objective_energy']:.1f} (episode 0) -> "
            f"{last['objective_energy']:.1f} (episode {int(last['episode'])}); discomfort "
            f"{first['discomfort_kh']:.2f} -> {last['discomfort_kh']:.2f} K*h; wrote {folder}{joint}"
        )


@_command(app, "finetune-report")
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
    from bsel.policies.curves import load_curves, summarise_curves
    from bsel.validation.baseline import BaselineReport, fixed_fraction_baseline

    try:
        curves = load_curves(folder)
    except FileNotFoundError as exc:
        _fail_exc(exc)
    if baseline_file is not None:
        try:
            lines = [ln for ln in baseline_file.read_text(encoding="utf-8").splitlines() if ln.startswith("{")]
            if not lines:
                raise ValueError(f"{baseline_file}: no JSON line (write it with bsel baseline --json)")
            baseline = BaselineReport.from_dict(json.loads(lines[-1]))
        except (OSError, ValueError) as exc:
            _fail_exc(exc)
    elif building is not None:
        spec = resolve_building(building, weather)
        first = curves.iloc[0]
        baseline = fixed_fraction_baseline(
            spec, str(first["start"]), int(first["days"]), objective=str(first["objective"]), workers=workers
        )
    else:
        _fail("give --baseline FILE or --building B (to simulate the default and the fixed fractions)", 2)
    try:
        summary = summarise_curves(curves, baseline)
    except ValueError as exc:
        _fail_exc(exc)
    text = summary.to_markdown()
    (folder / "report.md").write_text(text + "\n", encoding="utf-8")
    summary.mean_curves.to_csv(folder / "curves.csv")
    typer.echo(text)
    typer.echo(f"wrote {folder / 'report.md'} and {folder / 'curves.csv'}")


@_command(app, "energy-check")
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
        _fail_exc(exc)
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
    typer.echo(f"{'HVAC total':<16}{k.total_kwh:>12.1f}{reference:>16.1f}   {_pct(change)}")
    typer.echo(f"meters in the model: {', '.join(result.meters_present)}")
    if as_json:
        out = {"building": spec.key, "start": start, "days": days, "total_kwh": k.total_kwh}
        out.update({"energyplus_total_kwh": reference, "relative_difference": change, "end_uses": rows})
        typer.echo(json.dumps(out))


@_command(app)
def baseline(
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    start: str = typer.Option("01-01", "--start", help="first day MM-DD"),
    days: int = typer.Option(31, "--days", help="number of days"),
    objective: str = typer.Option("site", "--objective", help=OBJECTIVE_HELP),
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
    from bsel.validation.baseline import fixed_fraction_baseline

    spec = resolve_building(building, weather)
    goal = _objective(objective, weights, comfort)
    if per_zone:
        _per_zone_reference(spec, start, days, goal, tolerance, workers, max_runs, db, ray_address)
        return
    try:
        grid = _parse_floats(fractions, "--fractions")
        report = fixed_fraction_baseline(
            spec,
            start,
            days,
            objective=goal,
            fractions=grid,
            tolerance=tolerance,
            workers=workers,
            ray_address=ray_address,
        )
    except ValueError as exc:
        _fail_exc(exc)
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
            f"{k['gas_kwh']:>11.1f}{k['discomfort_kh']:>16.2f}  {_pct(k['energy_change'])} {mark}"
        )
    if report.best is None:
        typer.echo("best fixed fraction: none beats the default controller")
    else:
        b = report.fixed[report.best]
        typer.echo(f"best fixed fraction: {report.best:.2f} ({_pct(b['energy_change'])} objective energy)")
    if as_json:
        typer.echo(json.dumps(report.to_dict(), allow_nan=False))


def _per_zone_reference(spec, start, days, goal, tolerance, workers, max_runs, db, ray_address) -> None:
    """``bsel baseline --per-zone``: the search, a per-zone table and the JSON line."""
    import time

    from bsel.provenance import cpu_model
    from bsel.validation.refine import per_zone_reference

    store = None
    if db is not None:
        from bsel.store import ResultsStore

        store = ResultsStore(db)
    t0 = time.perf_counter()
    try:
        result, default = per_zone_reference(
            spec,
            start,
            days,
            objective=goal,
            tolerance=tolerance,
            workers=workers,
            max_runs=max_runs,
            store=store,
            ray_address=ray_address,
            progress=lambda r, b, what: typer.echo(f"  {r}/{b} runs: {what}", err=True),
        )
    except ValueError as exc:
        _fail_exc(exc)
    wall = time.perf_counter() - t0
    k = result.kpis
    change = (k["objective_energy"] - default["objective_energy"]) / abs(default["objective_energy"])
    typer.echo(f"{spec.key}, {days} days from {start}; objective: {goal.describe()}")
    typer.echo(f"{'zone':<34}{'floor':>8}  per-zone constant")
    floors = {z.name: z.min_flow_fraction for z in spec.load().zones}
    for z, pid in result.assignment.items():
        floor = floors.get(z)
        typer.echo(f"{z:<34}{('sched.' if floor is None else f'{floor:.3f}'):>8}  {pid or 'default (the floor)'}")
    typer.echo(
        f"default: {default['objective_energy']:.1f} {goal.unit}, discomfort {default['discomfort_kh']:.2f} K*h; "
        f"per-zone constants: {k['objective_energy']:.1f} ({_pct(change)}), discomfort {k['discomfort_kh']:.2f} K*h "
        f"(limit {result.discomfort_limit_kh:.2f}); start {result.start}; {result.runs} runs, {result.sweeps} "
        f"sweep(s), {'converged' if result.converged else 'budget spent'}, {wall:.0f} s"
    )
    data = {
        "format": "bsel-per-zone-reference/1",
        "building": spec.key,
        "start": start,
        "days": int(days),
        "objective": goal.to_dict(),
        "default": default,
        "energy_change": change,
        "cpu": cpu_model(),
        **result.to_dict(),
        "wall_s": wall,
    }
    typer.echo(json.dumps(data, allow_nan=False))


@_command(app, "ground-truth")
def ground_truth_cmd(
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    start: str = typer.Option("01-15", "--start", help="first day MM-DD"),
    days: int = typer.Option(14, "--days", help="number of days"),
    protocol: str = typer.Option("all-zones", "--protocol", help="all-zones (one run per policy) or one-zone"),
    reward: str = typer.Option("site", "--objective", "--reward", help=OBJECTIVE_HELP),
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
    library = _load_library(library_dir, library_set, objective=reward)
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
        _fail_exc(exc)
    if best:
        b = summary["best_gt"]
        typer.echo(
            f"Best GT: {b['total_kwh']:.1f} kWh against the default's {b['default_total_kwh']:.1f} "
            f"({100 * b['change_total_kwh']:+.1f} %), discomfort {b['discomfort_kh']:.2f} against "
            f"{b['default_discomfort_kh']:.2f} K*h per zone"
        )
    typer.echo(json.dumps(summary, default=str))


@_command(app)
def metrics(
    logs: Path = typer.Argument(..., help="log CSV the rankings are computed from"),
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    start: str = typer.Option("01-15", "--start", help="ground-truth period start MM-DD"),
    days: int = typer.Option(14, "--days", help="ground-truth period length"),
    protocol: str = typer.Option("all-zones", "--protocol"),
    reward: str = typer.Option("site", "--objective", "--reward", help=OBJECTIVE_HELP),
    db: Path = typer.Option(Path("results/bsel.duckdb"), "--db", help="DuckDB results file"),
    library_dir: Path | None = typer.Option(None, "--library", help=LIBRARY_HELP),
    library_set: str = typer.Option("", "--library-set", help=LIBRARY_SET_HELP),
    out: Path | None = typer.Option(None, "--out", help="write the per-zone table as CSV"),
) -> None:
    """Spearman and normalised Regret@k of every method against the stored ground truth, per zone."""
    from bsel.experiments.ground_truth import metrics_for_logs
    from bsel.store import ResultsStore

    spec = resolve_building(building, weather)
    library = _load_library(library_dir, library_set, objective=reward)
    table_of_logs = _load_logs([logs], spec)
    try:
        table = metrics_for_logs(spec, library, ResultsStore(db), table_of_logs, start, days, protocol, reward)
    except (KeyError, ValueError, FileNotFoundError) as exc:
        _fail_exc(exc)
    if out is not None:
        table.to_csv(out, index=False)
    summary = table.attrs.get("summary")
    typer.echo(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if summary is not None:
        typer.secho("\nmean over zones", bold=True)
        typer.echo(summary.to_string(index=False, float_format=lambda v: f"{v:.3f}"))


@_command(experiments_app, "ppo-check")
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
        _fail_exc(exc)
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


@_command(experiments_app, "thesis")
def experiments_thesis(
    budget: str = typer.Option("small", "--budget", help="tiny, small, medium or full"),
    out_dir: Path = typer.Option(Path("docs"), "--out", help="folder for RESULTS.md and its plots"),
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
    of each; writes docs/RESULTS.md with figures and CSVs. Resumable: simulations are found again in --db."""
    from bsel.experiments.thesis import run_thesis_experiments

    command = f"bsel experiments thesis --budget {budget} --parts {parts} --workers {workers}"
    if library_set:
        command += f" --library-set {library_set}"
    overrides = None
    if policies is not None:
        command += f" --policies {policies}"
        overrides = {"n_policies": policies}
    library = _load_library(library_dir, library_set, objective="heating")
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


@_command(experiments_app, "seasonality")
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
        _fail_exc(exc)
    library = study_library(_load_library(library_dir, library_set, objective="heating"), thesis_budget)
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


@_command(library_app, "info")
def library_info(
    library_dir: Path = typer.Option(DEFAULT_LIBRARY_DIR, "--library", help=FOLDER_HELP),
    as_json: bool = typer.Option(False, "--json", help="print JSON"),
) -> None:
    """Summarise the policy library (policies per zone, variants, weights, seeds, provenance)."""
    from bsel.policies import PolicyLibrary
    from bsel.policies.library import LibraryError

    try:
        library = PolicyLibrary.load(library_dir)
    except LibraryError as exc:
        _fail_exc(exc)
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


@_command(library_app, "report")
def library_report(
    library_dir: Path = typer.Option(DEFAULT_LIBRARY_DIR, "--library", help=FOLDER_HELP),
) -> None:
    """Write REPORT.md (learning curves, energy vs the default controller and, with a baseline.json in the
    folder, vs the best fixed fraction; behaviour spread vs w) with plots."""
    from bsel.policies.library import LibraryError
    from bsel.policies.report import write_report

    try:
        out = write_report(library_dir)
    except (LibraryError, ValueError) as exc:
        _fail_exc(exc)
    typer.echo(f"wrote {out}")


@_command(bench_app, "control-loop")
def bench_control_loop(repeats: int = typer.Option(3, help="runs of each kind; the median is reported")) -> None:
    """January of B_Denver under a callable controller versus the same run with no callback (ratio)."""
    from bsel.bench.control_loop import main

    main(repeats)


@_command(bench_app, "train-episode")
def bench_train_episode(repeats: int = typer.Option(2, help="runs of each kind; the median is reported")) -> None:
    """One PPO training episode (January, building A, 15 zones) versus the bare simulation (ratio)."""
    from bsel.bench.train_episode import main

    main(repeats)


@_command(bench_app, "ope")
def bench_ope(
    library_dir: Path = typer.Option(DEFAULT_LIBRARY_DIR, "--library", help=FOLDER_HELP),
    policies: int = typer.Option(960, help="bank size: the library repeated or cut to it (0: as it is)"),
    threads: int = typer.Option(2, help="torch threads: 2 on an idle 2-core machine, 1 while another job uses a core"),
) -> None:
    """Rank the whole library for all zones of sample_logs/B_Denver_jan.csv with all five methods vs a loop."""
    from bsel.bench.ope import main

    main(library_dir, policies=policies, threads=threads)


@_command(bench_app, "sweep")
def bench_sweep(
    policies: int = typer.Option(8, help="policies in the ground-truth sweep"),
    start: str = typer.Option("01-03", "--start", help="first simulated day MM-DD"),
    days: int = typer.Option(2, "--days", help="simulated days per run"),
) -> None:
    """A ground-truth sweep with 1 and then 2 Ray workers (speed-up), and one policy run against the bare
    simulation of the same model and period (ratio per run)."""
    from bsel.bench.sweep import main

    main(policies, days=days, start=start)


@_command(bench_app, "validate")
def bench_validate(
    building: str = typer.Option("B_SF", "--building", "-b", help="bundled building"),
    days: int = typer.Option(31, help="days from 01-01"),
    workers: int = typer.Option(2, help="parallel simulations of the guard"),
) -> None:
    """A guarded validation of a month (selection from the sample logs, not timed) against a bare simulation."""
    from bsel.bench.validate import main

    main(building, days, workers)


@_command(bench_app, "refine")
def bench_refine(
    building: str = typer.Option("B_SF", "--building", "-b", help="bundled building with sample logs"),
    days: int = typer.Option(31, help="days from 01-01"),
    workers: int = typer.Option(2, help="parallel simulations"),
    budget: int = typer.Option(300, help="the refinement's simulation budget"),
) -> None:
    """The default flow's refinement of a month (selection from the sample logs): simulations and wall time."""
    from bsel.bench.refine import main

    main(building, days, workers, budget)


@_command(bench_app, "app")
def bench_app_cmd() -> None:
    """Time from a fresh session to the Rankings page showing the default result, cold and warm."""
    from bsel.bench.app import main

    main([])


def main() -> None:  # pragma: no cover - console entry
    app()


if __name__ == "__main__":  # pragma: no cover
    app()
