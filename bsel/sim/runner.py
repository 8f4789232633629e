"""The runner: owns one EnergyPlus state per run and simulates a patched model under a controller.

Like Sinergym's simulator, it creates a fresh state per run (``reset_state`` crashes on the ASHRAE models),
resolves every handle once when the API data is ready and validates it, never actuates during warm-up or sizing,
accumulates per-step energies in the end-of-system-timestep callback (zone-timestep reads hold only the last HVAC
sub-step), catches exceptions raised inside callbacks and re-raises them after the run, turns an EnergyPlus failure
into a :class:`SimulationError` carrying the severe and fatal lines of ``eplusout.err``, and deletes the state in
``finally``.

Step alignment: record ``k`` holds the state observed at the start of step ``k`` (end of step ``k-1``), the minimum
fraction in effect during step ``k`` and the energy used during step ``k``; the action chosen at the start of step
``k`` is what EnergyPlus applies during step ``k``.
"""

from __future__ import annotations

import datetime as dt
import shutil
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from bsel.energy import (
    CARRIER_BY_KEY,
    CARRIER_GROUPS,
    CARRIERS,
    END_USES,
    group_column,
    heating_coil_carrier,
    heating_coil_variable,
    meter_name,
)
from bsel.errors import SimulationFailure
from bsel.sim.attribution import split_zone_energy
from bsel.sim.kpis import RunKPIs, compute_kpis
from bsel.sim.patch import PatchedModel
from bsel.sim.ventilation import DELIVERED_VARIABLE, zone_requirements, zone_volumes
from bsel.spaces import ACTION_HIGH, ACTION_LOW, STATE_DIM, STEP_MINUTES

J_PER_KWH = 3.6e6
KIND_RUN_PERIOD_WEATHER = 3  # EnergyPlus KindOfSim::RunPeriodWeather
#: pyenergyplus is not re-entrant across threads of one process for state creation; serialise run starts.
_API_LOCK = threading.Lock()
_API = None


def energyplus_api():
    """The process-wide ``EnergyPlusAPI`` (loading the library once)."""
    global _API
    with _API_LOCK:
        if _API is None:
            from pyenergyplus.api import EnergyPlusAPI

            _API = EnergyPlusAPI()
    return _API


def _callback_registry() -> list:
    """pyenergyplus keeps every registered callback in a module-global list, forever (so that ctypes never frees a
    callback EnergyPlus may still call); the runner removes its own once the state is deleted, or every closure and
    the arrays it holds would leak for the life of the process."""
    from pyenergyplus import runtime

    return runtime.all_callbacks


def _release_callbacks(callbacks: list) -> None:
    if not callbacks:
        return
    with _API_LOCK:
        registry = _callback_registry()
        mine = {id(cb) for cb in callbacks}
        registry[:] = [cb for cb in registry if id(cb) not in mine]


class SimulationError(SimulationFailure):
    """EnergyPlus failed, or a handle was invalid; ``severe_lines`` holds the severe/fatal lines of eplusout.err."""

    def __init__(self, message: str, severe_lines: list[str] | None = None):
        self.severe_lines = severe_lines or []
        detail = "\n".join(self.severe_lines[:30])
        super().__init__(message + (f"\n{detail}" if detail else ""))


class SimulationTimeout(SimulationError):
    """A run went past its wall-time limit (``SimulationRunner.run(max_wall_s=...)``) and was stopped."""


@dataclass(frozen=True)
class StepInfo:
    """What a controller is told besides the states, at the start of step ``step``.

    Attributes
    ----------
    step : index of the step in the run (0-based).
    timestamp : start of the step.
    reheat_kwh : ``[Z]`` zone reheat energy of the previous step (kWh; zeros at step 0).
    cooling_kwh : ``[Z]`` cooling energy of each zone's air loop in the previous step (kWh).
    hvac_on : ``[Z]`` whether each zone's air loop ran in the previous step.
    last : whether this is the final step of the run.
    default_action : ``[Z]`` the model's own minimum fraction for this step (what the default controller sets).
    zone_energy : ``[Z, G]`` each zone's share of the building's HVAC energy in the previous step, per carrier
        group (kWh, :data:`bsel.energy.CARRIER_GROUPS` order; :mod:`bsel.sim.attribution`; zeros at step 0).
        Computed only for a controller whose attribute ``needs_zone_energy`` is true (zeros otherwise).
    discomfort_kh : ``[Z]`` each zone's discomfort in the previous step (K*h; zeros at step 0; like
        ``zone_energy``, only for a controller that needs it).
    """

    step: int
    timestamp: dt.datetime
    reheat_kwh: np.ndarray
    cooling_kwh: np.ndarray
    hvac_on: np.ndarray
    last: bool
    default_action: np.ndarray
    zone_energy: np.ndarray | None = None
    discomfort_kh: np.ndarray | None = None


#: A controller maps per-zone states ``[Z, 6]`` (bsel.spaces order) to per-zone minimum fractions ``[Z]`` in
#: [0.1, 1]; returning ``None`` leaves the model's own schedule in effect for that step.
Controller = Callable[[np.ndarray, StepInfo], "np.ndarray | None"]


@dataclass
class SimulationResult:
    """Outcome of one run.

    Attributes
    ----------
    records : per-step, per-zone rows in the log format (:mod:`bsel.logs.schema`) plus ``fan_kwh`` and setpoints.
    kpis : run KPIs (HVAC energy per carrier group and end use, discomfort).
    zone_kpis : per-zone reheat, its carrier, the zone's share of the HVAC energy per carrier group, discomfort
        and mean action.
    meters : run totals (kWh) of every HVAC end-use meter the model has (``Heating:NaturalGas``, ...); a meter the
        model lacks is not a key (the model has nothing metered there).
    wall_s : wall-clock seconds of the simulation.
    warnings : number of warnings EnergyPlus reported.
    hvac_timesteps : HVAC system timesteps EnergyPlus took in the run period (at least one per 15-minute step;
        more when it shortens the system timestep, which it does more often when the actions vary).
    """

    records: pd.DataFrame
    kpis: RunKPIs
    zone_kpis: pd.DataFrame
    meters: dict[str, float]
    wall_s: float
    warnings: int = 0
    out_dir: Path | None = None
    extra: dict = field(default_factory=dict)
    hvac_timesteps: int = 0
    meters_present: list[str] = field(default_factory=list)


def read_err_lines(err_path: Path) -> tuple[list[str], int]:
    """Severe and fatal lines (with their continuation lines) of an ``eplusout.err``, and the warning count."""
    if not err_path.exists():
        return [], 0
    lines = err_path.read_text(errors="replace").splitlines()
    out, keep, warnings = [], False, 0
    for line in lines:
        stripped = line.strip()
        if "** Severe  **" in line or "**  Fatal  **" in line:
            out.append(stripped)
            keep = True
        elif "**   ~~~   **" in line and keep:
            out.append(stripped)
        else:
            keep = False
        if "** Warning **" in line:
            warnings += 1
    return out, warnings


class SimulationRunner:
    """Simulates a :class:`~bsel.sim.patch.PatchedModel` with a weather file under a controller.

    Parameters
    ----------
    patched : the patched model (its zones, actuators and period).
    weather : EPW weather file.
    keep_output : keep EnergyPlus's output folder (``result.out_dir``); deleted otherwise.
    """

    def __init__(self, patched: PatchedModel, weather: str | Path, *, keep_output: bool = False):
        self.patched = patched
        self.model = patched.model
        self.weather = Path(weather)
        if not self.weather.exists():
            raise FileNotFoundError(f"weather file not found: {self.weather}")
        self.keep_output = keep_output
        self.zones = self.model.zone_names
        loops = list(self.model.air_loops)
        self.loop_index = np.array([loops.index(z.air_loop) for z in self.model.zones])
        self.loops = loops
        self.groups = list(CARRIER_GROUPS)
        self._group_index = {g: i for i, g in enumerate(self.groups)}
        #: (end use, carrier, meter name) of every HVAC end-use meter bsel looks for
        self.meter_candidates = [(e, c, meter_name(e, c)) for e in END_USES for c in CARRIERS]

    # -- variables ----------------------------------------------------------------------------------------------
    def _requests(self) -> dict[str, list[tuple[str, str]]]:
        zone_vars = {
            "temp": [("Zone Mean Air Temperature", z.name) for z in self.model.zones],
            "rh": [("Zone Air Relative Humidity", z.name) for z in self.model.zones],
            "occ": [("Zone People Occupant Count", z.name) for z in self.model.zones],
            "hsp": [("Zone Thermostat Heating Setpoint Temperature", z.name) for z in self.model.zones],
            "csp": [("Zone Thermostat Cooling Setpoint Temperature", z.name) for z in self.model.zones],
            "frac": [("Zone Air Terminal Minimum Air Flow Fraction", z.terminal) for z in self.model.zones],
            "reheat": [
                (heating_coil_variable(z.reheat_coil_type, z.reheat_fuel_type), z.reheat_coil) for z in self.model.zones
            ],
            "flow": [("System Node Mass Flow Rate", z.terminal_outlet_node) for z in self.model.zones],
            "oa": [(DELIVERED_VARIABLE, z.name) for z in self.model.zones],
        }
        # the model's own scheduled minima, followed by the default controller of a controllable patch
        self._default_schedules = {
            i: v for i, v in enumerate(self.patched.defaults[z] for z in self.zones) if isinstance(v, str)
        }
        zone_vars["default_sched"] = [("Schedule Value", v) for v in self._default_schedules.values()]
        cooling, fans = [], []
        for li, loop in enumerate(self.loops):
            info = self.model.air_loops[loop]
            for ctype, cname in info.cooling_coils:
                if ctype == "CoilSystem:Cooling:DX":
                    continue
                cooling.append((li, (_cooling_variable(ctype), cname)))
            for _ftype, fname in info.fans:
                fans.append((li, ("Fan Electricity Energy", fname)))
        self._cooling_loop = np.array([li for li, _ in cooling], dtype=int)
        self._fan_loop = np.array([li for li, _ in fans], dtype=int)
        # air-loop heating coils: those with their own carrier (consumption) and the plant-fed ones (heat)
        reheat_coils = {z.reheat_coil.lower() for z in self.model.zones}
        own_coils, water_coils = [], []
        for info in self.model.air_loops.values():
            for ctype, cname in info.heating_coils:
                if cname.lower() in reheat_coils:
                    continue
                fuel = self.model.coil_fuel_type(ctype, cname)
                carrier = heating_coil_carrier(ctype, fuel)
                variable = (heating_coil_variable(ctype, fuel), cname)
                if carrier is None:
                    water_coils.append(variable)
                else:
                    own_coils.append((self._group_index[CARRIER_BY_KEY[carrier].group], variable))
        listed = {n.lower() for _, n in water_coils}
        water_coils += [
            ("Heating Coil Heating Energy", n)
            for n in self.model.water_heating_coils
            if n.lower() not in reheat_coils and n.lower() not in listed
        ]
        self._own_coil_group = np.array([g for g, _ in own_coils], dtype=int)
        return {
            **zone_vars,
            "cooling": [v for _, v in cooling],
            "fan": [v for _, v in fans],
            "own_coil": [v for _, v in own_coils],
            "water_coil": water_coils,
            "env": [
                ("Site Outdoor Air Drybulb Temperature", "Environment"),
                ("Site Direct Solar Radiation Rate per Area", "Environment"),
            ],
        }

    def run(
        self,
        controller: Controller | None = None,
        *,
        progress: Callable[[int, int], None] | None = None,
        max_wall_s: float | None = None,
    ) -> SimulationResult:
        """Simulate the period; ``controller=None`` runs the model's own (default) controller.

        ``progress(step, n_steps)`` is called about every simulated day. ``max_wall_s``: stop EnergyPlus and raise
        :class:`SimulationTimeout` once the run (sizing and warm-up included) has taken this many seconds.
        """
        api = energyplus_api()
        ex = api.exchange
        raw = ex.api  # direct ctypes entry points, for the per-step hot path
        get_var, get_meter, set_act = raw.getVariableValue, raw.getMeterValue, raw.setActuatorValue
        patched = self.patched
        n_steps, n_zones, n_loops = patched.n_steps, len(self.zones), len(self.loops)
        requests = self._requests()
        out_dir = Path(tempfile.mkdtemp(prefix="bsel-eplus-"))
        # -- per-step record arrays [n_steps, Z]
        rec = {k: np.zeros((n_steps, n_zones)) for k in ("temp", "rh", "occ", "hsp", "csp", "frac", "reheat", "action")}
        rec["oa"] = np.full((n_steps, n_zones), np.nan)  # NaN: EnergyPlus reports no ventilation for the zone
        loop_cool = np.zeros((n_steps, n_loops))
        loop_fan = np.zeros((n_steps, n_loops))
        env = np.zeros((n_steps, 2))
        n_cool, n_fan = len(self._cooling_loop), len(self._fan_loop)
        n_own, n_water = len(requests["own_coil"]), len(requests["water_coil"])
        meter_plan: list[tuple] = []  # (end use, carrier, name) of the meters the model has, in read order
        # what the end-of-system-timestep callback adds up, in this order: reheat [Z], cooling coils [n_cool],
        # fans [n_fan], air-loop heating coils with their own carrier [n_own], other hot-water coils [n_water]
        # (variables), summed over the system timesteps of a step, then the end-use meters (their last value in
        # the step); one flat accumulator keeps the hot path to two numpy ops. The arrays are sized once the meters
        # are resolved. The zones' supply air flow (the weights of the shared energy) is read once per step with
        # the states: its value at the step's last system timestep.
        bounds = np.cumsum([0, n_zones, n_cool, n_fan, n_own, n_water])
        n_summed = int(bounds[-1])
        cool_slice = slice(bounds[1], bounds[2])
        fan_slice = slice(bounds[2], bounds[3])
        own_slice = slice(bounds[3], bounds[4])
        water_slice = slice(bounds[4], bounds[5])
        flows = np.zeros((n_steps, n_zones))
        buf: dict[str, np.ndarray] = {}
        handles: dict[str, list[int]] = {}
        # what the zone-timestep callback reads, in one pass: the fraction in effect [Z], outdoor temperature and
        # solar, temperature, humidity, setpoints [Z each], occupancy where the zone has people, default schedules
        read_plan: dict[str, slice] = {}
        zone_read: list[int] = []
        occ_zones: list[int] = []
        oa_zones: list[int] = []
        sum_vars: list[int] = []
        actuator_handles: list[int] = []
        meter_handles: list[int] = []
        ctx = {"step": -1, "error": None, "ready": False, "live": False, "hvac_steps": 0}
        step_delta = dt.timedelta(minutes=STEP_MINUTES)
        t0 = dt.datetime.combine(patched.first_day, dt.time())
        prev_info = {
            "reheat": np.zeros(n_zones),
            "cool": np.zeros(n_zones),
            "on": np.zeros(n_zones, dtype=bool),
            "energy": np.zeros((n_zones, len(self.groups))),
            "discomfort": np.zeros(n_zones),
        }
        step_h = STEP_MINUTES / 60
        report_every = max(1, 24 * patched.options.timesteps_per_hour)
        actuate_default = controller is None and patched.options.controllable
        floor_on = bool(patched.options.ventilation_floor)
        # the zone shares and discomfort of the previous step cost a split per step: only for controllers that
        # read them (``controller.needs_zone_energy``, e.g. training for a whole-building objective)
        wants_shares = bool(getattr(controller, "needs_zone_energy", False))
        default_values = np.array(
            [v if isinstance(v, float) else np.nan for v in (patched.defaults[z] for z in self.zones)]
        )
        sched_zones = list(self._default_schedules)

        n_groups = len(self.groups)
        floor_areas = np.array([z.floor_area_m2 for z in self.model.zones])
        reheat_group = [
            None if z.reheat_carrier is None else self._group_index[CARRIER_BY_KEY[z.reheat_carrier].group]
            for z in self.model.zones
        ]

        def split(sums: np.ndarray, flow: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            """Zone shares ``[K, Z, G]``, own reheat parts and building totals ``[K, G]`` (kWh) of accumulated
            step rows ``[K, ...]`` (already in kWh) and the zones' supply air flows ``[K, Z]`` (kg/s)."""
            k = len(sums)
            meter_steps = sums[:, n_summed:]
            building = np.zeros((k, n_groups))
            heating = np.zeros((k, n_groups))
            for j, (end_use, carrier, _name) in enumerate(meter_plan):
                g = self._group_index[carrier.group]
                building[:, g] += meter_steps[:, j]
                if end_use.key == "heating":
                    heating[:, g] += meter_steps[:, j]
            coil_consumption = np.zeros((k, n_groups))
            for i, g in enumerate(self._own_coil_group):
                coil_consumption[:, g] += sums[:, own_slice][:, i]
            zone, own = split_zone_energy(
                building,
                heating,
                np.maximum(sums[:, :n_zones], 0.0),
                reheat_group,
                coil_consumption,
                sums[:, water_slice].sum(axis=1),
                flow,
                floor_areas,
            )
            return zone, own, building

        state = api.state_manager.new_state()

        def resolve(st) -> None:
            bad = []
            for key, items in requests.items():
                hs = []
                for name, k in items:
                    h = ex.get_variable_handle(st, name, k)
                    if h < 0 and key not in ("occ", "oa"):  # no People / no air-loop ventilation: stated absences
                        bad.append(f"{name} [{k}]")
                    hs.append(h)
                handles[key] = hs
            for zone in self.zones:
                ctype, key = patched.actuators[zone]
                h = ex.get_actuator_handle(st, ctype, "Schedule Value", key)
                if h < 0:
                    bad.append(f"actuator {ctype} Schedule Value [{key}]")
                actuator_handles.append(h)
            for end_use, carrier, name in self.meter_candidates:
                h = ex.get_meter_handle(st, name)
                if h >= 0:  # EnergyPlus makes an end-use meter only where something uses that carrier
                    meter_handles.append(h)
                    meter_plan.append((end_use, carrier, name))
            if not meter_plan:
                bad.append("every HVAC end-use meter (Heating/Cooling/Fans/...:<carrier>)")
            if bad:
                raise SimulationError(f"{self.model.source.name}: invalid EnergyPlus handles: " + "; ".join(bad))
            sum_vars.extend(
                handles["reheat"] + handles["cooling"] + handles["fan"] + handles["own_coil"] + handles["water_coil"]
            )
            buf["acc"] = np.zeros(bounds[-1] + len(meter_handles))
            buf["sums"] = np.zeros((n_steps, bounds[-1] + len(meter_handles)))
            occ_zones.extend(i for i, h in enumerate(handles["occ"]) if h >= 0)
            oa_zones.extend(i for i, h in enumerate(handles["oa"]) if h >= 0)
            for key in ("frac", "flow", "env", "temp", "rh", "hsp", "csp", "occ", "default_sched", "oa"):
                valid = [h for h in handles[key] if h >= 0]  # only occupancy and ventilation may lack a handle
                read_plan[key] = slice(len(zone_read), len(zone_read) + len(valid))
                zone_read.extend(valid)
            ctx["ready"] = True

        def active(st) -> bool:
            """True from the first step of the weather run period on (sizing and warm-up days come first and
            never return; once true it stays true, so the check costs nothing in the run period)."""
            if ctx["live"]:
                return True
            if not ctx["ready"]:
                if not ex.api_data_fully_ready(st):
                    return False
                resolve(st)
            ctx["live"] = not ex.warmup_flag(st) and ex.kind_of_sim(st) == KIND_RUN_PERIOD_WEATHER
            return ctx["live"]

        def close_step(k: int) -> None:
            """Store the energies accumulated during step k."""
            acc = buf["acc"]
            buf["sums"][k] = acc
            rec["reheat"][k] = acc[:n_zones]
            loop_cool[k] = np.bincount(self._cooling_loop, acc[cool_slice], minlength=n_loops)
            loop_fan[k] = np.bincount(self._fan_loop, acc[fan_slice], minlength=n_loops)
            acc[:] = 0.0

        def on_system_step(st) -> None:
            if ctx["error"] is not None:
                return
            try:
                if not active(st) or ctx["step"] < 0:
                    return
                ctx["hvac_steps"] += 1
                values = [get_var(st, h) for h in sum_vars]
                acc = buf["acc"]
                np.add(acc[:n_summed], values, out=acc[:n_summed])
                # a meter's current value is its running total over the zone timestep so far (it adds every
                # system timestep itself): the value at the last system timestep of a step is the step's total
                acc[n_summed:] = [get_meter(st, h) for h in meter_handles]
                if ctx["step"] == n_steps - 1:  # earlier steps: read once, at the start of the next step
                    rec["frac"][ctx["step"]] = [get_var(st, h) for h in handles["frac"]]
                    rec["oa"][ctx["step"], oa_zones] = [get_var(st, h) for h in handles["oa"] if h >= 0]
                    flows[ctx["step"]] = [get_var(st, h) for h in handles["flow"]]
            except BaseException as exc:  # noqa: BLE001 - re-raised after the run
                ctx["error"] = exc
                api.runtime.stop_simulation(st)

        def on_zone_step(st) -> None:
            if ctx["error"] is not None:
                return
            try:
                if max_wall_s is not None and time.perf_counter() - started > max_wall_s:
                    raise SimulationTimeout(
                        f"{self.model.source.name}: stopped after {max_wall_s:.0f} s of wall time (its limit), "
                        f"at step {ctx['step'] + 1} of {n_steps}"
                    )
                if not active(st):
                    return
                k = ctx["step"] + 1
                if k >= n_steps:
                    return
                values = np.array([get_var(st, h) for h in zone_read])
                if k > 0:
                    # the fraction in effect during step k - 1: still the value of its last system timestep,
                    # since this step's HVAC has not been simulated yet
                    rec["frac"][k - 1] = values[read_plan["frac"]]
                    rec["oa"][k - 1, oa_zones] = values[read_plan["oa"]]
                    flows[k - 1] = values[read_plan["flow"]]
                    close_step(k - 1)
                    prev = k - 1
                    prev_info["reheat"] = rec["reheat"][prev] / J_PER_KWH
                    prev_info["cool"] = loop_cool[prev][self.loop_index] / J_PER_KWH
                    prev_info["on"] = loop_fan[prev][self.loop_index] > 0
                    if wants_shares:
                        prev_info["energy"] = split(buf["sums"][prev : prev + 1] / J_PER_KWH, flows[prev : prev + 1])[
                            0
                        ][0]
                        t = rec["temp"][prev]
                        off = np.maximum(rec["hsp"][prev] - t, 0.0) + np.maximum(t - rec["csp"][prev], 0.0)
                        prev_info["discomfort"] = off * (rec["occ"][prev] > 0) * step_h
                elif (ex.month(st), ex.day_of_month(st)) != (patched.first_day.month, patched.first_day.day):
                    raise SimulationError(
                        f"run period starts on {ex.month(st)}-{ex.day_of_month(st)}, expected {patched.options.start}"
                    )
                ctx["step"] = k
                env[k] = values[read_plan["env"]]
                for key in ("temp", "rh", "hsp", "csp"):
                    rec[key][k] = values[read_plan[key]]
                rec["occ"][k, occ_zones] = values[read_plan["occ"]]
                default_values[sched_zones] = values[read_plan["default_sched"]]
                if actuate_default:
                    rec["action"][k] = default_values
                    for i, h in enumerate(actuator_handles):
                        set_act(st, h, float(default_values[i]))
                elif controller is not None:
                    stamp = t0 + k * step_delta
                    states = np.empty((n_zones, STATE_DIM))
                    states[:, 0] = env[k, 0]
                    states[:, 1] = env[k, 1]
                    states[:, 2] = stamp.hour
                    states[:, 3] = rec["rh"][k]
                    states[:, 4] = rec["temp"][k]
                    states[:, 5] = rec["occ"][k] > 0
                    info = StepInfo(
                        k,
                        stamp,
                        prev_info["reheat"],
                        prev_info["cool"],
                        prev_info["on"],
                        k == n_steps - 1,
                        default_values.copy(),
                        prev_info["energy"],
                        prev_info["discomfort"],
                    )
                    actions = controller(states, info)
                    if actions is not None:
                        actions = np.clip(np.asarray(actions, dtype=float).reshape(n_zones), ACTION_LOW, ACTION_HIGH)
                        if floor_on:  # the model's own minimum of the step is the zone's ventilation floor
                            actions = np.maximum(actions, default_values)
                        rec["action"][k] = actions
                        for i, h in enumerate(actuator_handles):
                            set_act(st, h, float(actions[i]))
                if progress is not None and k % report_every == 0:
                    progress(k, n_steps)
            except BaseException as exc:  # noqa: BLE001 - re-raised after the run
                ctx["error"] = exc
                api.runtime.stop_simulation(st)

        started = time.perf_counter()
        own_callbacks: list = []
        try:
            api.runtime.set_console_output_status(state, False)
            for items in requests.values():
                for name, key in items:
                    ex.request_variable(state, name, key)
            with _API_LOCK:
                registry = _callback_registry()
                n_before = len(registry)
                api.runtime.callback_begin_zone_timestep_after_init_heat_balance(state, on_zone_step)
                api.runtime.callback_end_system_timestep_after_hvac_reporting(state, on_system_step)
                own_callbacks.extend(registry[n_before:])
            rc = api.runtime.run_energyplus(state, ["-w", str(self.weather), "-d", str(out_dir), str(patched.path)])
            wall = time.perf_counter() - started
            if ctx["error"] is not None:
                raise ctx["error"]
            severe, warnings = read_err_lines(out_dir / "eplusout.err")
            if rc != 0:
                raise SimulationError(f"EnergyPlus failed on {self.model.source.name} (exit code {rc})", severe)
            if ctx["step"] != n_steps - 1:
                raise SimulationError(
                    f"EnergyPlus simulated {ctx['step'] + 1} of {n_steps} steps of {self.model.source.name}",
                    severe,
                )
            close_step(n_steps - 1)
        finally:
            api.state_manager.delete_state(state)
            _release_callbacks(own_callbacks)
            if not self.keep_output:
                shutil.rmtree(out_dir, ignore_errors=True)
        if progress is not None:
            progress(n_steps, n_steps)

        sums = buf["sums"] / J_PER_KWH
        meter_steps = sums[:, n_summed:]  # [K, n_meters] kWh
        by_end_use: dict[str, float] = {e.key: 0.0 for e in END_USES}
        for j, (end_use, _carrier, _name) in enumerate(meter_plan):
            by_end_use[end_use.key] += float(meter_steps[:, j].sum())
        zone_energy, own_energy, building = split(sums, flows)
        records = self._records(
            t0, step_delta, env, rec, loop_cool, loop_fan, controller is not None, zone_energy, flows=flows
        )
        meter_totals = {name: float(meter_steps[:, j].sum()) for j, (_e, _c, name) in enumerate(meter_plan)}
        kpis, zone_kpis = compute_kpis(
            records,
            floor_area_m2=self.model.floor_area_m2,
            by_group={g: float(building[:, i].sum()) for i, g in enumerate(self.groups)},
            by_end_use=by_end_use,
            step_hours=STEP_MINUTES / 60,
            sim_seconds=wall,
        )
        zone_kpis["reheat_coil_type"] = [z.reheat_coil_type for z in self.model.zones]
        zone_kpis["reheat_carrier"] = [z.reheat_carrier or "plant (hot water)" for z in self.model.zones]
        zone_kpis["reheat_paid_kwh"] = own_energy.sum(axis=(0, 2))
        return SimulationResult(
            records=records,
            kpis=kpis,
            zone_kpis=zone_kpis,
            meters=meter_totals,
            wall_s=wall,
            meters_present=[name for _e, _c, name in meter_plan],
            warnings=warnings,
            out_dir=out_dir if self.keep_output else None,
            hvac_timesteps=ctx["hvac_steps"],
        )

    def _required_outdoor_air(self, occupants: np.ndarray) -> np.ndarray:
        return _required_outdoor_air_of(self.model, occupants)

    def _records(
        self, t0, step_delta, env, rec, loop_cool, loop_fan, actuated: bool, zone_energy, *, flows=None
    ) -> pd.DataFrame:
        n_steps, n_zones = rec["temp"].shape
        stamps = pd.date_range(t0, periods=n_steps, freq=step_delta)
        cool = loop_cool[:, self.loop_index] / J_PER_KWH
        fan = loop_fan[:, self.loop_index] / J_PER_KWH
        frac = rec["frac"]
        frame = pd.DataFrame(
            {
                "timestamp": np.repeat(stamps.values, n_zones),
                "zone": np.tile(np.array(self.zones, dtype=object), n_steps),
                "outdoor_temp_c": np.repeat(env[:, 0], n_zones),
                "direct_solar_w_m2": np.repeat(np.maximum(env[:, 1], 0.0), n_zones),
                "hour": np.repeat(stamps.hour.values, n_zones).astype(np.int64),
                "zone_rh_pct": np.clip(rec["rh"], 0.0, 100.0).ravel(),
                "zone_temp_c": rec["temp"].ravel(),
                "occupied": (rec["occ"] > 0).astype(np.int64).ravel(),
                "action": np.clip(frac, 0.0, 1.0).ravel(),
                "reheat_kwh": np.maximum(rec["reheat"] / J_PER_KWH, 0.0).ravel(),
                "cooling_kwh": np.maximum(cool, 0.0).ravel(),
                "hvac_on": (fan > 0).astype(np.int64).ravel(),
                "fan_kwh": np.maximum(fan, 0.0).ravel(),
                "heating_setpoint_c": rec["hsp"].ravel(),
                "cooling_setpoint_c": rec["csp"].ravel(),
                "outdoor_air_m3s": rec["oa"].ravel(),
                "outdoor_air_required_m3s": self._required_outdoor_air(rec["occ"]).ravel(),
            }
        )
        for g, group in enumerate(self.groups):
            frame[group_column(group)] = zone_energy[:, :, g].ravel()
        if flows is not None:  # the zone's supply air mass flow at the step's last system timestep (the split's weight)
            frame["supply_air_kg_s"] = flows.ravel()
        if actuated:
            frame["commanded_action"] = rec["action"].ravel()
        return frame


def _required_outdoor_air_of(model, occupants: np.ndarray) -> np.ndarray:
    """``[K, Z]`` each zone's outdoor-air requirement per step (m3/s; NaN where the model states none)."""
    names = model.zone_names
    requirements = zone_requirements(model.epjson, names)
    volumes = zone_volumes(model.epjson, names)
    out = np.full(occupants.shape, np.nan)
    for i, z in enumerate(model.zones):
        req = requirements[z.name]
        if req is not None:
            out[:, i] = req.required_m3s(occupants[:, i], z.floor_area_m2, volumes[z.name])
    return out


def _cooling_variable(coil_type: str) -> str:
    if "DX" in coil_type:
        return "Cooling Coil Electricity Energy"
    return "Cooling Coil Total Cooling Energy"
