"""``bsel rank``, ``bsel select`` and ``bsel export``: the library ranked per zone, the two-step selection
(:mod:`bsel.workflows.select`) and the deployable zip (:mod:`bsel.workflows.export`)."""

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
    pct,
    resolve_building,
    selection_config,
)
from bsel.objective import DEFAULT_OBJECTIVE

app = typer.Typer()


@command(app)
def rank(
    logs: list[Path] = typer.Argument(..., help="log CSV file(s) of the target building"),
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
    method: str = typer.Option("gk", "--method", "-m", help="ipw, snipw, gk, gn or snip"),
    reward: str = typer.Option(DEFAULT_OBJECTIVE, "--objective", "--reward", help=OBJECTIVE_HELP),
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
    table = load_logs(logs, spec)
    library = load_library(library_dir, library_set, objective=reward)
    config = selection_config(reward=reward, seed=seed)
    try:
        ranking = rank_all(library, table, method, config, zones=zone or None)
    except (KeyError, ValueError) as exc:
        fail_exc(exc)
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
            fail(f"--anchor: give a minimum fraction (0.1 ... 1) or 'best', not {text!r}", 2)
    from bsel.sim import SimulationError
    from bsel.workflows.select import best_fixed_anchor

    try:
        choice = best_fixed_anchor(spec, table, objective, workers=2)
    except (ValueError, SimulationError) as exc:
        fail_exc(exc)
    if choice.fraction is None:
        typer.echo(
            f"anchor: no fixed fraction beats the building's controller over {choice.period}; the two OPE steps pick"
        )
        return None
    typer.echo(
        f"anchor: the best fixed fraction over {choice.period} is {choice.fraction:g} "
        f"({pct(choice.energy_change)} {objective} energy)"
    )
    return choice.fraction


@command(app)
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
    reward: str = typer.Option(DEFAULT_OBJECTIVE, "--objective", "--reward", help=OBJECTIVE_HELP),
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
    from bsel.workflows.select import select_policies

    spec = resolve_building(building, weather)
    table = load_logs(logs, spec)
    library = load_library(library_dir, library_set, objective=reward)
    anchor_value = _anchor_value(anchor, spec, table, reward)
    config = selection_config(
        step3_method=step3,
        step5_method=step5,
        reward=reward,
        top_k=k,
        k_clusters=clusters,
        seed=seed,
        anchor=anchor_value,
    )
    try:
        selection = select_policies(spec, library, table, config, zones=zone or None)
    except (KeyError, ValueError) as exc:
        fail_exc(exc)
    selection.to_json(out)
    weak = []
    for z, sel in selection.zones.items():
        best = sel.top_k[0] if sel.top_k else None
        anchored = sel.diagnostics.get("anchor", anchor_value)
        if best is None:
            score = "score -"
        elif anchored is not None:
            score = f"acts {-best.score:.4f} from {anchored:g}"
        else:
            score = f"score {best.score:.5g}"
        evidence = sel.diagnostics.get("evidence", "-")
        if z in selection.model_only_zones:
            evidence = "rests on the model alone"
        typer.echo(f"{z:<34} -> {sel.policy_id:<28} cluster {sel.cluster}/{sel.n_clusters}  {score}  {evidence}")
        if evidence == "weak":
            weak.append(z)
            for reason in sel.diagnostics.get("evidence_reasons", []):
                typer.echo(f"    weak evidence: {reason}")
    if selection.model_only_zones:
        from bsel.logs.credit_basis import zones_by_reason

        by_reason = zones_by_reason(selection.model_only_zones)
        typer.echo(
            f"{len(selection.model_only_zones)} zone(s) without meter-based credit under {reward} (the pick of such "
            "a zone rests on the model alone: no OPE score, the policy acting like the anchor, else like the zone's "
            "logged minimum fraction; check it with bsel validate):"
        )
        for why, names in by_reason.items():
            typer.echo(f"    {', '.join(names)}: {why}")
    if weak:
        from bsel.selection.evidence import EXPLORATION_ADVICE

        typer.echo(
            f"{len(weak)} of {len(selection.zones)} zones have weak evidence: {EXPLORATION_ADVICE} "
            "(for a simulated building: bsel logs generate B --explore 0.1 ...)"
        )
    typer.echo(f"wrote {out}")


@command(app)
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
    from bsel.workflows.export import export_picks

    library = load_library(library_dir, library_set, selection=selection)
    report = None
    if validation is not None:
        try:
            report = json.loads(validation.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            fail(f"{validation}: cannot read the validation report ({exc})")
    try:
        path = export_picks(selection, library, out, validation=report, allow_unvalidated=unvalidated)
    except (FileNotFoundError, KeyError, ValueError) as exc:
        fail_exc(exc)
    typer.echo(f"wrote {path}")
