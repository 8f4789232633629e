"""Patching a copy of a model for a bsel run (the user's file is never written).

A patched model has: one weather-file run period of any start date and length (year :data:`SIM_YEAR`), no sizing-
period simulations, 4 steps per hour, up to 50 warm-up days (clears the ASHRAE office's warm-up convergence errors),
optional north-axis rotation, blinds and occupancy without the lunch dip, trimmed reporting, and a scheduled
minimum-flow actuator per VAV zone initialised to the model's own value, so that a run with no actuation reproduces
the unpatched model.
"""

from __future__ import annotations

import datetime as dt
import json
import re
from dataclasses import dataclass
from pathlib import Path

from bsel.sim.model import BuildingModel, ModelError
from bsel.spaces import ACTION_LOW, SIM_YEAR, STEPS_PER_HOUR

#: Reporting objects removed from a patched model (bsel reads values through the API instead).
REPORTING_OBJECTS = (
    "Output:Variable",
    "Output:Meter",
    "Output:Meter:MeterFileOnly",
    "Output:Meter:Cumulative",
    "Output:Table:SummaryReports",
    "Output:Table:Monthly",
    "Output:Table:TimeBins",
    "Output:VariableDictionary",
    "Output:SQLite",
    "Output:EnergyManagementSystem",
    "Output:Surfaces:Drawing",
    "Output:Surfaces:List",
    "Output:Constructions",
    "Output:Schedules",
    "Output:DebuggingData",
    "Output:Diagnostics",
    "OutputControl:Table:Style",
    "OutputControl:ReportingTolerances",
)
ACTUATOR_SUFFIX = " MinFlow Sched"
#: warm-up days EnergyPlus may take before the run period (``Building.maximum_number_of_warmup_days``, EnergyPlus's
#: own default): the bundled models converge within about 11; a model that never converges (the outpatient's
#: operating rooms oscillate by about 0.4 K against a 0.2 K tolerance) would otherwise repeat its first day up to the
#: model's own limit (50) before every run, whatever the run's length.
MAX_WARMUP_DAYS = 25


@dataclass(frozen=True)
class PatchOptions:
    """How to patch a model for one run.

    Attributes
    ----------
    start : first simulated day, ``"MM-DD"``.
    days : number of simulated days (>= 1); the period must end within the year.
    timesteps_per_hour : zone time steps per hour (bsel logs use 4, i.e. 15 minutes).
    north_axis_deg : degrees added to ``Building.north_axis`` (rotation of the whole building).
    blinds : add interior shades switched on by high solar on the window (200 W/m2).
    no_lunch_dip : lift the occupancy schedules' 12:00-13:00 dip to the level around it.
    max_warmup_days : ``Building.maximum_number_of_warmup_days`` (replaces the model's; its minimum is lowered to
        it where the model asks for more).
    controllable : size each terminal for the lowest action (design minimum ``min(model value, 0.1)``) so that
        the whole action range [0.1, 1] takes effect. EnergyPlus never lets a VAV box's flow go below the design
        minimum fraction it was sized with (the schedule's value at sizing), whatever the actuator says; with
        ``controllable=False`` the schedule starts at the model's own value and a run with no actuation reproduces
        the unpatched model exactly, but actions below that value have no effect. With ``controllable=True`` the
        runner's default controller actuates the model's own values every step (close to, not exactly, the
        unpatched model's energy: the reheat coils are sized for the lower minimum).
    meter_report : keep an ``Output:SQLite`` with run-period meters and reheat-coil totals (for checks).
    ventilation_floor : never let an action go below the model's own minimum fraction of the step (what the
        default controller sets; in the ASHRAE 90.1 prototypes it is the zone's ventilation minimum): every
        controller's action is raised to it before EnergyPlus sees it. ``False`` lowers the floor to the action
        range's 0.1 knowingly (the thesis's set-up).
    end_use_report : write EnergyPlus's own end-use table (``eplustbl.csv``, the Annual Building Utility
        Performance Summary over the run period), the independent reference for bsel's energy accounting
        (:func:`bsel.sim.reports.read_end_use_table`).
    """

    start: str = "01-01"
    days: int = 31
    timesteps_per_hour: int = STEPS_PER_HOUR
    north_axis_deg: float = 0.0
    blinds: bool = False
    no_lunch_dip: bool = False
    max_warmup_days: int = MAX_WARMUP_DAYS
    controllable: bool = True
    ventilation_floor: bool = True
    meter_report: bool = False
    end_use_report: bool = False

    def period(self) -> tuple[dt.date, dt.date]:
        """First and last simulated day (inclusive)."""
        m = re.fullmatch(r"(\d{1,2})-(\d{1,2})", self.start.strip())
        if not m:
            raise ValueError(f"start date {self.start!r}: expected MM-DD, e.g. 01-15")
        try:
            first = dt.date(SIM_YEAR, int(m.group(1)), int(m.group(2)))
        except ValueError as exc:
            raise ValueError(f"start date {self.start!r}: {exc}") from exc
        if self.days < 1:
            raise ValueError(f"days must be at least 1, got {self.days}")
        last = first + dt.timedelta(days=self.days - 1)
        if last.year != SIM_YEAR:
            raise ValueError(f"a run from {self.start} for {self.days} days runs past 31 December")
        return first, last


def _set_run_period(epjson: dict, first: dt.date, last: dt.date) -> None:
    epjson["RunPeriod"] = {
        "bsel run period": {
            "begin_month": first.month,
            "begin_day_of_month": first.day,
            "begin_year": SIM_YEAR,
            "end_month": last.month,
            "end_day_of_month": last.day,
            "end_year": SIM_YEAR,
            "apply_weekend_holiday_rule": "No",
            "use_weather_file_daylight_saving_period": "No",
            "use_weather_file_holidays_and_special_days": "No",
            "use_weather_file_rain_indicators": "Yes",
            "use_weather_file_snow_indicators": "Yes",
        }
    }
    for control in epjson.get("SimulationControl", {}).values():
        control["run_simulation_for_sizing_periods"] = "No"
        control["run_simulation_for_weather_file_run_periods"] = "Yes"
        control["do_hvac_sizing_simulation_for_sizing_periods"] = "No"
    # ASHRAE models ship RunPeriodControl:DaylightSavingTime etc.; drop DST so timestamps are standard time
    epjson.pop("RunPeriodControl:DaylightSavingTime", None)


def _add_min_flow_schedules(
    epjson: dict, model: BuildingModel, controllable: bool
) -> tuple[dict[str, tuple[str, str]], dict[str, float | str]]:
    """Point every VAV terminal at its own minimum-fraction schedule.

    Returns zone -> (actuator component type, schedule name), and zone -> the model's own minimum (a constant
    fraction, or the name of the model's schedule whose ``Schedule Value`` the default controller follows).
    """
    actuators: dict[str, tuple[str, str]] = {}
    defaults: dict[str, float | str] = {}
    terminals = epjson["AirTerminal:SingleDuct:VAV:Reheat"]
    constants = epjson.setdefault("Schedule:Constant", {})
    uses: dict[str, int] = {}
    for zone in model.zones:
        if zone.min_flow_schedule:
            uses[zone.min_flow_schedule.lower()] = uses.get(zone.min_flow_schedule.lower(), 0) + 1
    for zone in model.zones:
        term = terminals[zone.terminal]
        name = zone.name + ACTUATOR_SUFFIX
        if zone.min_flow_method == "Constant":
            defaults[zone.name] = float(zone.min_flow_fraction)
            value = min(defaults[zone.name], ACTION_LOW) if controllable else defaults[zone.name]
            constants[name] = {"hourly_value": value}
            actuators[zone.name] = ("Schedule:Constant", name)
        else:
            sched = zone.min_flow_schedule
            for stype in ("Schedule:Compact", "Schedule:Year", "Schedule:File", "Schedule:Constant"):
                if sched in epjson.get(stype, {}):
                    break
            else:
                raise ModelError(f"{model.source.name}: schedule {sched!r} of terminal {zone.terminal!r} not found")
            defaults[zone.name] = sched
            if controllable:
                constants[name] = {"hourly_value": min(_schedule_min(epjson[stype][sched]), ACTION_LOW)}
                actuators[zone.name] = ("Schedule:Constant", name)
            else:
                # keep the model's own schedule (an un-actuated run is identical); copy it when shared
                if uses[sched.lower()] > 1:
                    epjson[stype][name] = json.loads(json.dumps(epjson[stype][sched]))
                    sched = name
                actuators[zone.name] = (stype, sched)
        term["zone_minimum_air_flow_input_method"] = "Scheduled"
        term["minimum_air_flow_fraction_schedule_name"] = actuators[zone.name][1]
        term.pop("constant_minimum_air_flow_fraction", None)
    return actuators, defaults


def _schedule_min(schedule: dict) -> float:
    """Smallest numeric value listed in a schedule object (1.0 when none is found)."""
    values = [f.get("field") for f in schedule.get("data", []) if isinstance(f.get("field"), int | float)]
    if "hourly_value" in schedule:
        values.append(schedule["hourly_value"])
    return float(min(values)) if values else 1.0


def _add_blinds(epjson: dict) -> None:
    """Interior shades on every window, on when the solar on the window exceeds 200 W/m2."""
    epjson.setdefault("WindowMaterial:Shade", {})["bsel Interior Shade"] = {
        "solar_transmittance": 0.3,
        "solar_reflectance": 0.5,
        "visible_transmittance": 0.3,
        "visible_reflectance": 0.5,
        "infrared_hemispherical_emissivity": 0.9,
        "infrared_transmittance": 0.0,
        "thickness": 0.005,
        "conductivity": 0.1,
        "shade_to_glass_distance": 0.05,
        "top_opening_multiplier": 0.5,
        "bottom_opening_multiplier": 0.5,
        "left_side_opening_multiplier": 0.5,
        "right_side_opening_multiplier": 0.5,
        "airflow_permeability": 0.0,
    }
    surfaces = epjson.get("BuildingSurface:Detailed", {})
    windows_by_zone: dict[str, list[str]] = {}
    for win_name, win in epjson.get("FenestrationSurface:Detailed", {}).items():
        if str(win.get("surface_type", "")).lower() != "window":
            continue
        wall = surfaces.get(win.get("building_surface_name", ""), {})
        zone = wall.get("zone_name")
        if zone:
            windows_by_zone.setdefault(zone, []).append(win_name)
    controls = epjson.setdefault("WindowShadingControl", {})
    for i, (zone, windows) in enumerate(sorted(windows_by_zone.items()), start=1):
        controls[f"bsel Shading {zone}"] = {
            "zone_name": zone,
            "shading_control_sequence_number": 1,
            "shading_type": "InteriorShade",
            "shading_device_material_name": "bsel Interior Shade",
            "shading_control_type": "OnIfHighSolarOnWindow",
            "setpoint": 200.0,
            "shading_control_is_scheduled": "No",
            "glare_control_is_active": "No",
            "type_of_slat_angle_control_for_blinds": "FixedSlatAngle",
            "multiple_surface_control_type": "Sequential",
            "fenestration_surfaces": [{"fenestration_surface_name": w} for w in windows],
        }
        del i


def _occupancy_schedules(epjson: dict) -> set[str]:
    return {
        p["number_of_people_schedule_name"]
        for p in epjson.get("People", {}).values()
        if p.get("number_of_people_schedule_name")
    }


def _remove_lunch_dip(epjson: dict) -> int:
    """Lift the value of the 12:00-13:00 interval of occupancy ``Schedule:Compact`` to its neighbours' level."""
    changed = 0
    compact = epjson.get("Schedule:Compact", {})
    for name in _occupancy_schedules(epjson):
        sched = compact.get(name)
        if not sched:
            continue
        fields = sched["data"]
        for i, item in enumerate(fields):
            value = item.get("field")
            if not (isinstance(value, str) and value.replace(" ", "").lower() == "until:13:00"):
                continue
            if i + 1 >= len(fields) or i < 2:
                continue
            before, here = fields[i - 1].get("field"), fields[i + 1].get("field")
            after = fields[i + 3].get("field") if i + 3 < len(fields) else None
            numbers = [v for v in (before, after) if isinstance(v, int | float)]
            if isinstance(here, int | float) and numbers and here < min(numbers):
                fields[i + 1]["field"] = min(numbers)
                changed += 1
    return changed


def _trim_reporting(epjson: dict, meter_report: bool, end_use_report: bool = False) -> None:
    for key in REPORTING_OBJECTS:
        epjson.pop(key, None)
    epjson["OutputControl:Files"] = {
        "OutputControl:Files 1": {
            "output_csv": "No",
            "output_mtr": "No",
            "output_eso": "No",
            "output_eio": "No",
            "output_tabular": "Yes" if end_use_report else "No",
            "output_sqlite": "Yes" if meter_report else "No",
            "output_json": "No",
            "output_audit": "No",
            "output_space_sizing": "No",
            "output_zone_sizing": "No",
            "output_system_sizing": "No",
            "output_dxf": "No",
            "output_bnd": "No",
            "output_rdd": "No",
            "output_mdd": "No",
            "output_mtd": "No",
            "output_shd": "No",
            "output_dfs": "No",
            "output_glhe": "No",
            "output_delightin": "No",
            "output_delighteldmp": "No",
            "output_delightdfdmp": "No",
            "output_edd": "No",
            "output_dbg": "No",
            "output_perflog": "No",
            "output_tarcog": "No",
            "output_extshd": "No",
            "output_screen": "No",
            "output_plant_component_sizing": "No",
        }
    }
    if end_use_report:
        epjson["Output:Table:SummaryReports"] = {
            "Output:Table:SummaryReports 1": {"reports": [{"report_name": "AnnualBuildingUtilityPerformanceSummary"}]}
        }
        epjson["OutputControl:Table:Style"] = {"OutputControl:Table:Style 1": {"column_separator": "Comma"}}
    if meter_report:
        epjson["Output:SQLite"] = {"Output:SQLite 1": {"option_type": "Simple"}}
        epjson["Output:Meter"] = {
            f"bsel meter {m}": {"key_name": m, "reporting_frequency": "RunPeriod"}
            for m in ("Electricity:HVAC", "NaturalGas:HVAC", "Heating:Electricity", "Fans:Electricity")
        }


@dataclass(frozen=True)
class PatchedModel:
    """A patched copy on disk, ready to simulate.

    Attributes
    ----------
    path : the patched epJSON file.
    model : the discovered model it came from.
    options : the patch options.
    actuators : zone -> (actuator component type, schedule name) of the minimum-fraction schedule.
    defaults : zone -> the model's own minimum fraction, or the name of the model's schedule giving it.
    first_day, last_day : the simulated period (inclusive).
    """

    path: Path
    model: BuildingModel
    options: PatchOptions
    actuators: dict[str, tuple[str, str]]
    defaults: dict[str, float | str]
    first_day: dt.date
    last_day: dt.date

    @property
    def n_steps(self) -> int:
        return self.options.days * 24 * self.options.timesteps_per_hour


def patch_model(model: BuildingModel, options: PatchOptions, out_dir: str | Path) -> PatchedModel:
    """Write a patched copy of ``model`` into ``out_dir`` (created) and return it."""
    first, last = options.period()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    epjson = model.copy_epjson()
    _set_run_period(epjson, first, last)
    epjson["Timestep"] = {"Timestep 1": {"number_of_timesteps_per_hour": options.timesteps_per_hour}}
    for building in epjson.get("Building", {}).values():
        building["maximum_number_of_warmup_days"] = int(options.max_warmup_days)
        building["minimum_number_of_warmup_days"] = min(
            int(building.get("minimum_number_of_warmup_days", 1)), int(options.max_warmup_days)
        )
        building["north_axis"] = float(building.get("north_axis", 0.0)) + options.north_axis_deg
    actuators, defaults = _add_min_flow_schedules(epjson, model, options.controllable)
    if options.blinds:
        _add_blinds(epjson)
    if options.no_lunch_dip:
        _remove_lunch_dip(epjson)
    _trim_reporting(epjson, options.meter_report, options.end_use_report)
    path = out_dir / "model.epJSON"
    path.write_text(json.dumps(epjson))
    return PatchedModel(
        path=path,
        model=model,
        options=options,
        actuators=actuators,
        defaults=defaults,
        first_day=first,
        last_day=last,
    )
