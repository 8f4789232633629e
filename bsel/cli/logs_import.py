"""``bsel logs import``: a BMS trend export (wide, long or one file per point) and its point map into bsel's logs."""

from __future__ import annotations

from pathlib import Path

import typer

from bsel.cli.common import BUILDING_HELP, WEATHER_HELP, command, fail, resolve_building
from bsel.cli.logs import app

__all__ = ["app"]


@command(app, "import")
def logs_import(
    files: list[Path] = typer.Argument(None, help="the trend export's CSV files"),
    building: str = typer.Option(..., "--building", "-b", help=BUILDING_HELP),
    point_map: Path | None = typer.Option(None, "--map", help="the point map CSV (point, zone, role, unit)"),
    out: Path = typer.Option(..., "--out", help="the logs CSV to write (or, with --template, the point map)"),
    template: bool = typer.Option(False, "--template", help="write a point-map template for the model's zones"),
    timezone: str = typer.Option("UTC", "--timezone", help="IANA time zone of timestamps without an offset"),
    max_fill_minutes: int = typer.Option(30, "--max-fill-minutes", help="longest gap filled (and flagged)"),
    absent: list[str] = typer.Option([], "--absent-carrier", help="a carrier group the building does not use"),
    meter_spread: str = typer.Option(
        "heating",
        "--meter-spread",
        help="how a meter read hourly or daily is spread over its 15-minute steps: heating (gas, district heating "
        "and other fuels by the heating proxy, the rest evenly) or even",
    ),
    weather: Path | None = typer.Option(None, "--weather", help=WEATHER_HELP),
) -> None:
    """Import a trend export into bsel's log format and print where every column came from; ``--template``
    writes the point map to fill in (with suggestions matched from the files' point names, if given)."""
    from bsel.logs import ImportConfig, import_trends, write_point_map_template
    from bsel.logs.trends import read_trends

    model = resolve_building(building, weather).load()
    if template:
        points = list(read_trends(files, timezone)) if files else []
        path = write_point_map_template(model, out, points=points)
        typer.echo(f"wrote {path}: one row per zone and role; fill in the point names, units and zones")
        return
    if not files or point_map is None:
        fail("logs import needs the export's files and --map (or --template to write a point map)", 2)
    config = ImportConfig(
        timezone=timezone,
        max_fill_minutes=max_fill_minutes,
        absent_carriers=tuple(absent),
        meter_spread=meter_spread,
    )
    result = import_trends(files, point_map, model, config, names=[str(f) for f in files], map_name=str(point_map))
    paths = result.write(out)
    typer.echo(result.report.to_text())
    typer.echo(f"wrote {', '.join(str(p) for p in paths)}")
