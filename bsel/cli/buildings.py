"""``bsel buildings``: the bundled buildings with their zones and air loops."""

from __future__ import annotations

import json

import typer

from bsel.buildings import BUILDING_KEYS, get_building
from bsel.cli.common import command

app = typer.Typer()


@command(app)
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
