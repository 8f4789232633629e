"""``bsel bench ...``: benchmarks that print their figures, the CPU, and one JSON line last."""

from __future__ import annotations

from pathlib import Path

import typer

from bsel.cli.common import FOLDER_HELP, command
from bsel.policies.library import DEFAULT_LIBRARY_DIR

app = typer.Typer(name="bench", help="Benchmarks printing figures (last line: one JSON object).", no_args_is_help=True)


@command(app, "control-loop")
def bench_control_loop(repeats: int = typer.Option(3, help="runs of each kind; the median is reported")) -> None:
    """January of B_Denver under a callable controller versus the same run with no callback (ratio)."""
    from bsel.bench.control_loop import main

    main(repeats)


@command(app, "train-episode")
def bench_train_episode(repeats: int = typer.Option(2, help="runs of each kind; the median is reported")) -> None:
    """One PPO training episode (January, building A, 15 zones) versus the bare simulation (ratio)."""
    from bsel.bench.train_episode import main

    main(repeats)


@command(app, "ope")
def bench_ope(
    library_dir: Path = typer.Option(DEFAULT_LIBRARY_DIR, "--library", help=FOLDER_HELP),
    zones: int | None = typer.Option(
        None, "--zones", help="the first N zones; above the bundled 15: the 86-zone outpatient building's logs"
    ),
    policies: int = typer.Option(960, help="bank size: the library repeated or cut to it (0: as it is)"),
    threads: int = typer.Option(2, help="zones scored at once, one torch thread each (1 while another job runs)"),
    loop_policies: int | None = typer.Option(None, "--loop-policies", help="policies of the per-policy loop"),
) -> None:
    """Rank the whole library for every zone of a building's logs with all five methods vs a per-policy loop."""
    from bsel.bench.ope import main

    main(library_dir, zones=zones, policies=policies, threads=threads, loop_policies=loop_policies)


@command(app, "sweep")
def bench_sweep(
    policies: int = typer.Option(8, help="policies in the ground-truth sweep"),
    start: str = typer.Option("01-03", "--start", help="first simulated day MM-DD"),
    days: int = typer.Option(2, "--days", help="simulated days per run"),
) -> None:
    """A ground-truth sweep with 1 and then 2 Ray workers (speed-up), and one policy run against the bare
    simulation of the same model and period (ratio per run)."""
    from bsel.bench.sweep import main

    main(policies, days=days, start=start)


@command(app, "validate")
def bench_validate(
    building: str = typer.Option("B_SF", "--building", "-b", help="bundled building"),
    days: int = typer.Option(31, help="days from 01-01"),
    workers: int = typer.Option(2, help="parallel simulations of the guard"),
) -> None:
    """A guarded validation of a month (selection from the sample logs, not timed) against a bare simulation."""
    from bsel.bench.validate import main

    main(building, days, workers)


@command(app, "refine")
def bench_refine(
    building: str = typer.Option("B_SF", "--building", "-b", help="bundled building with sample logs"),
    days: int = typer.Option(31, help="days from 01-01"),
    workers: int = typer.Option(2, help="parallel simulations"),
    budget: int = typer.Option(300, help="the refinement's simulation budget"),
) -> None:
    """The default flow's refinement of a month (selection from the sample logs): simulations and wall time."""
    from bsel.bench.refine import main

    main(building, days, workers, budget)


@command(app, "scale")
def bench_scale(
    days: int = typer.Option(31, help="days of the validation from 01-01"),
    log_days: int = typer.Option(14, "--log-days", help="days of logs generated from the building's controller"),
    screen_days: int = typer.Option(7, "--screen-days", help="days the refinement's search runs over"),
    workers: int = typer.Option(2, help="parallel simulations"),
    budget: int | None = typer.Option(None, help="the refinement's runs (default: half the zones)"),
) -> None:
    """The whole flow on RefBldgOutPatientNew2004 (86 zones): logs, selection, refinement, guarded validation."""
    from bsel.bench.scale import main

    main(days, log_days, screen_days, workers, budget)


@command(app, "cluster")
def bench_cluster(
    runs: int = typer.Option(8, help="simulations in the sweep"),
    days: int = typer.Option(2, help="days each"),
    cpus: int = typer.Option(1, help="CPUs per node"),
) -> None:
    """A sweep on a Ray cluster of one node against two (started with ray start on this machine)."""
    from bsel.bench.cluster import main

    main(runs, days, cpus)


@command(app, "app")
def bench_app_cmd() -> None:
    """Time from a fresh session to the Rankings page showing the default result, cold and warm."""
    from bsel.bench.app import main

    main([])
