"""Generating default-controller logs with EnergyPlus (``bsel logs generate``).

The building's own controller runs the period; with ``explore_band`` the minimum fraction of every zone is perturbed
at each step by a uniform random amount in ``[-band, +band]`` around the default (clipped to [0.1, 1]), seeded, so
that the logs carry some action variety and importance weights become informative.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from bsel.logs.schema import ALL_COLUMNS, SIM_YEAR
from bsel.provenance import stamp
from bsel.sim import PatchOptions, build_runner
from bsel.spaces import ACTION_HIGH, ACTION_LOW


@dataclass(frozen=True)
class GenerateConfig:
    """Options of ``bsel logs generate``.

    Attributes
    ----------
    start : first day, ``MM-DD`` (year 2017).
    days : number of days.
    explore_band : half-width of the uniform perturbation of the default fraction (0: the default controller).
    seed : seed of the perturbation.
    """

    start: str = "01-01"
    days: int = 14
    explore_band: float = 0.0
    seed: int = 0


class ExplorationController:
    """The default minimum fraction plus seeded uniform noise in ``[-band, band]``, clipped to [0.1, 1]."""

    def __init__(self, band: float, seed: int):
        if not 0 <= band <= 0.9:
            raise ValueError(f"explore band must be within [0, 0.9] (fraction units), got {band}")
        self.band = band
        self.rng = np.random.default_rng(seed)

    def __call__(self, states: np.ndarray, info) -> np.ndarray:
        noise = self.rng.uniform(-self.band, self.band, size=len(states))
        return np.clip(info.default_action + noise, ACTION_LOW, ACTION_HIGH)


def records_to_log_frame(records: pd.DataFrame) -> pd.DataFrame:
    """Runner records -> the log format's columns (in schema order)."""
    frame = records[[c for c in ALL_COLUMNS if c in records.columns]].copy()
    frame["timestamp"] = pd.to_datetime(frame["timestamp"]).dt.strftime("%Y-%m-%d %H:%M")
    return frame


def generate_logs(spec, config: GenerateConfig, out: str | Path, *, command: str | None = None, progress=None) -> dict:
    """Simulate ``spec`` (a :class:`bsel.buildings.BuildingSpec`) and write logs to ``out`` plus a JSON sidecar.

    ``command`` is the command line recorded in the sidecar (default: this process's argv).
    Returns the sidecar's content (command, code version, building, period, rows, KPIs).
    """
    out = Path(out)
    runner = build_runner(spec, PatchOptions(start=config.start, days=config.days))
    controller = ExplorationController(config.explore_band, config.seed) if config.explore_band > 0 else None
    result = runner.run(controller, progress=progress)
    frame = records_to_log_frame(result.records)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".tmp")
    frame.to_csv(tmp, index=False, float_format="%.6g")
    tmp.replace(out)
    sidecar = {
        **stamp(),
        **({"command": command} if command else {}),
        "building": spec.key,
        "model": spec.model_path.name,
        "weather": spec.weather_path.name,
        "start": f"{SIM_YEAR}-{config.start}",
        "days": config.days,
        "explore_band": config.explore_band,
        "seed": config.seed,
        "controller": "default" if controller is None else f"default + uniform(+-{config.explore_band})",
        "rows": len(frame),
        "zones": sorted(frame["zone"].unique().tolist()),
        "kpis": result.kpis.to_dict(),
        "hvac_meters": result.meters_present,
        "building_fingerprint": spec.fingerprint,
    }
    out.with_suffix(".json").write_text(json.dumps(sidecar, indent=2) + "\n")
    return sidecar


def sidecar_mismatch(csv_path: str | Path, spec) -> str | None:
    """Why the JSON sidecar of a generated log says it belongs to another building than ``spec`` (a
    :class:`bsel.buildings.BuildingSpec`), or ``None`` (no sidecar, no fingerprint in it, or the same building)."""
    side = Path(csv_path).with_suffix(".json")
    if not side.exists():
        return None
    try:
        recorded = json.loads(side.read_text()).get("building_fingerprint") or {}
    except (OSError, ValueError):
        return f"{side.name}: the sidecar is not readable JSON; the building of {Path(csv_path).name} is unchecked"
    mine = spec.fingerprint
    for key, what in (("model_digest", "model"), ("weather_digest", "weather file"), ("north_axis_deg", "rotation")):
        if key in recorded and recorded[key] != mine[key]:
            return (
                f"{Path(csv_path).name} was generated for {recorded.get('key', '?')} ({recorded.get('model')}, "
                f"{recorded.get('weather')}), whose {what} differs from {mine['key']}'s: the logs may not belong to "
                "this building"
            )
    return None
