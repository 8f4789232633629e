"""``bsel library train / info / report``: the policy library."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from bsel.cli.common import FOLDER_HELP, OBJECTIVE_HELP, command, fail_exc, parse_floats
from bsel.policies.library import DEFAULT_LIBRARY_DIR

app = typer.Typer(name="library", help="Train, inspect and report on the policy library.", no_args_is_help=True)


@command(app, "train")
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
            weights=parse_floats(weights, "--weights"),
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
            init_actions=parse_floats(init_actions, "--init-actions"),
            start_margin=start_margin,
            reward_scale=reward_scale,
            n_steps=n_steps,
            n_epochs=n_epochs,
            batch_size=batch_size,
            credit=credit,
            action_map=action_map,
        )
    except ValueError as exc:
        fail_exc(exc)
    summaries = train_library(config, log_path=str(log) if log else None, ray_address=ray_address)
    typer.echo(f"trained {len(summaries)} run(s) into {library_dir}")


@command(app, "info")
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
        fail_exc(exc)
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
    for made_by in summary["commands"]:
        typer.echo(f"  made by: {made_by}")


@command(app, "report")
def library_report(
    library_dir: Path = typer.Option(DEFAULT_LIBRARY_DIR, "--library", help=FOLDER_HELP),
) -> None:
    """Write REPORT.md (learning curves, energy vs the default controller and, with a baseline.json in the
    folder, vs the best fixed fraction; behaviour spread vs w) with plots."""
    from bsel.policies.library import LibraryError
    from bsel.workflows.library import library_report

    try:
        out = library_report(library_dir)
    except (LibraryError, ValueError) as exc:
        fail_exc(exc)
    typer.echo(f"wrote {out}")
