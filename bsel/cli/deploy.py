"""``bsel deploy``: run an exported package against the building's points, safely (see docs/DEPLOY.md)."""

from __future__ import annotations

from pathlib import Path

import typer

from bsel.cli.common import command

app = typer.Typer()

__all__ = ["app"]


@command(app, "deploy")
def deploy(
    package: Path = typer.Argument(..., help="the zip written by bsel export"),
    transport: str = typer.Option("csv", "--transport", help="csv (a shared folder) or bacnet (BACnet/IP)"),
    folder: Path | None = typer.Option(None, "--folder", help="the CSV folder (--transport csv)"),
    bacnet_map: Path | None = typer.Option(None, "--bacnet-map", help="the BACnet point map JSON (--transport bacnet)"),
    shadow: bool = typer.Option(False, "--shadow", help="only log what would be written"),
    zones: list[str] = typer.Option([], "--zones", help="control only this zone (repeat the option for more)"),
    interval: float = typer.Option(900.0, "--interval", help="seconds between steps"),
    log_dir: Path | None = typer.Option(None, "--log-dir", help="the runtime's log folder"),
    steps: int | None = typer.Option(None, "--steps", help="stop after this many steps (default: until a signal)"),
    stale_after: float = typer.Option(
        1.0,
        "--stale-after",
        help="a point measured more than this many steps before the step's time is stale and hands its zone back",
    ),
    frozen_after: float = typer.Option(
        16.0,
        "--frozen-after",
        help="a zone or outdoor temperature or humidity whose value has not changed for more than this many steps "
        "is frozen and hands its zone back (BACnet readings are stamped when read: this is their staleness rule); "
        "0 turns the rule off",
    ),
) -> None:
    """Each step: read the zones' points, run the policies, write each zone's minimum-flow setpoint; every zone
    goes back to the building's own controller on stale, frozen or bad inputs, a policy error, and on exit."""
    from bsel.runtime import SafetyConfig
    from bsel.runtime import deploy as run_deploy

    safety = SafetyConfig(stale_after_steps=stale_after, frozen_after_steps=frozen_after if frozen_after else None)
    n = run_deploy(
        package, transport=transport, folder=folder, bacnet_map=bacnet_map, shadow=shadow, zones=zones or None,
        interval_s=interval, log_dir=log_dir, steps=steps, safety=safety,
    )  # fmt: skip
    typer.echo(f"{n} step(s) run; every zone handed back to the building's controller")
