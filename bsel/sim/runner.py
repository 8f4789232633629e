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

from bsel.logs.schema import STEP_MINUTES
from bsel.sim.kpis import RunKPIs, compute_kpis
from bsel.sim.patch import PatchedModel
from bsel.spaces import ACTION_HIGH, ACTION_LOW, STATE_DIM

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


class SimulationError(RuntimeError):
    """EnergyPlus failed, or a handle was invalid; ``severe_lines`` holds the severe/fatal lines of eplusout.err."""

    def __init__(self, message: str, severe_lines: list[str] | None = None):
        self.severe_lines = severe_lines or []
        detail = "\n".join(self.severe_lines[:30])
        super().__init__(message + (f"\n{detail}" if detail else ""))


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
    """

    step: int
    timestamp: dt.datetime
    reheat_kwh: np.ndarray
    cooling_kwh: np.ndarray
    hvac_on: np.ndarray
    last: bool
    default_action: np.ndarray


#: A controller maps per-zone states ``[Z, 6]`` (bsel.spaces order) to per-zone minimum fractions ``[Z]`` in
#: [0.1, 1]; returning ``None`` leaves the model's own schedule in effect for that step.
Controller = Callable[[np.ndarray, StepInfo], "np.ndarray | None"]


@dataclass
class SimulationResult:
    """Outcome of one run.

    Attributes
    ----------
    records : per-step, per-zone rows in the log format (:mod:`bsel.logs.schema`) plus ``fan_kwh`` and setpoints.
    kpis : run KPIs (method.md 8).
    zone_kpis : per-zone reheat, cooling, discomfort and mean action.
    meters : run totals of EnergyPlus meters, kWh (``Electricity:HVAC``, ``NaturalGas:HVAC``).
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

    # -- variables ----------------------------------------------------------------------------------------------
    def _requests(self) -> dict[str, list[tuple[str, str]]]:
        zone_vars = {
            "temp": [("Zone Mean Air Temperature", z.name) for z in self.model.zones],
            "rh": [("Zone Air Relative Humidity", z.name) for z in self.model.zones],
            "occ": [("Zone People Occupant Count", z.name) for z in self.model.zones],
            "hsp": [("Zone Thermostat Heating Setpoint Temperature", z.name) for z in self.model.zones],
            "csp": [("Zone Thermostat Cooling Setpoint Temperature", z.name) for z in self.model.zones],
            "frac": [("Zone Air Terminal Minimum Air Flow Fraction", z.terminal) for z in self.model.zones],
            "reheat": [(_reheat_variable(z.reheat_coil_type), z.reheat_coil) for z in self.model.zones],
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
        return {
            **zone_vars,
            "cooling": [v for _, v in cooling],
            "fan": [v for _, v in fans],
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
    ) -> SimulationResult:
        """Simulate the period; ``controller=None`` runs the model's own (default) controller.

        ``progress(step, n_steps)`` is called about every simulated day.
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
        loop_cool = np.zeros((n_steps, n_loops))
        loop_fan = np.zeros((n_steps, n_loops))
        env = np.zeros((n_steps, 2))
        meters = np.zeros((n_steps, 2))
        n_cool, n_fan = len(self._cooling_loop), len(self._fan_loop)
        # what the end-of-system-timestep callback adds up, in this order: reheat [Z], cooling coils [n_cool],
        # fans [n_fan] (variables), then the two meters; one flat accumulator keeps the hot path to one numpy op
        acc = np.zeros(n_zones + n_cool + n_fan + 2)
        cool_slice = slice(n_zones, n_zones + n_cool)
        fan_slice = slice(n_zones + n_cool, n_zones + n_cool + n_fan)
        handles: dict[str, list[int]] = {}
        # what the zone-timestep callback reads, in one pass: the fraction in effect [Z], outdoor temperature and
        # solar, temperature, humidity, setpoints [Z each], occupancy where the zone has people, default schedules
        read_plan: dict[str, slice] = {}
        zone_read: list[int] = []
        occ_zones: list[int] = []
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
        }
        report_every = max(1, 24 * patched.options.timesteps_per_hour)
        actuate_default = controller is None and patched.options.controllable
        default_values = np.array(
            [v if isinstance(v, float) else np.nan for v in (patched.defaults[z] for z in self.zones)]
        )
        sched_zones = list(self._default_schedules)

        state = api.state_manager.new_state()

        def resolve(st) -> None:
            bad = []
            for key, items in requests.items():
                hs = []
                for name, k in items:
                    h = ex.get_variable_handle(st, name, k)
                    if h < 0 and key not in ("occ",):
                        bad.append(f"{name} [{k}]")
                    hs.append(h)
                handles[key] = hs
            for zone in self.zones:
                ctype, key = patched.actuators[zone]
                h = ex.get_actuator_handle(st, ctype, "Schedule Value", key)
                if h < 0:
                    bad.append(f"actuator {ctype} Schedule Value [{key}]")
                actuator_handles.append(h)
            for name in ("Electricity:HVAC", "NaturalGas:HVAC"):
                meter_handles.append(ex.get_meter_handle(st, name))
            if meter_handles[0] < 0:
                bad.append("meter Electricity:HVAC")
            if bad:
                raise SimulationError(f"{self.model.source.name}: invalid EnergyPlus handles: " + "; ".join(bad))
            sum_vars.extend(handles["reheat"] + handles["cooling"] + handles["fan"])
            occ_zones.extend(i for i, h in enumerate(handles["occ"]) if h >= 0)
            for key in ("frac", "env", "temp", "rh", "hsp", "csp", "occ", "default_sched"):
                valid = [h for h in handles[key] if h >= 0]  # only occupancy may lack a handle (no People)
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
            rec["reheat"][k] = acc[:n_zones]
            loop_cool[k] = np.bincount(self._cooling_loop, acc[cool_slice], minlength=n_loops)
            loop_fan[k] = np.bincount(self._fan_loop, acc[fan_slice], minlength=n_loops)
            meters[k] = acc[-2:]
            acc[:] = 0.0

        def on_system_step(st) -> None:
            if ctx["error"] is not None:
                return
            try:
                if not active(st) or ctx["step"] < 0:
                    return
                ctx["hvac_steps"] += 1
                values = [get_var(st, h) for h in sum_vars]
                values.append(get_meter(st, meter_handles[0]))
                values.append(get_meter(st, meter_handles[1]) if meter_handles[1] >= 0 else 0.0)
                np.add(acc, values, out=acc)
                if ctx["step"] == n_steps - 1:  # earlier steps: read once, at the start of the next step
                    rec["frac"][ctx["step"]] = [get_var(st, h) for h in handles["frac"]]
            except BaseException as exc:  # noqa: BLE001 - re-raised after the run
                ctx["error"] = exc
                api.runtime.stop_simulation(st)

        def on_zone_step(st) -> None:
            if ctx["error"] is not None:
                return
            try:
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
                    close_step(k - 1)
                    prev = k - 1
                    prev_info["reheat"] = rec["reheat"][prev] / J_PER_KWH
                    prev_info["cool"] = loop_cool[prev][self.loop_index] / J_PER_KWH
                    prev_info["on"] = loop_fan[prev][self.loop_index] > 0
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
                    )
                    actions = controller(states, info)
                    if actions is not None:
                        actions = np.clip(np.asarray(actions, dtype=float).reshape(n_zones), ACTION_LOW, ACTION_HIGH)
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

        records = self._records(t0, step_delta, env, rec, loop_cool, loop_fan, controller is not None)
        meter_totals = {
            "Electricity:HVAC": float(meters[:, 0].sum() / J_PER_KWH),
            "NaturalGas:HVAC": float(meters[:, 1].sum() / J_PER_KWH),
        }
        kpis, zone_kpis = compute_kpis(
            records,
            floor_area_m2=self.model.floor_area_m2,
            hvac_electricity_kwh=meter_totals["Electricity:HVAC"],
            gas_kwh=meter_totals["NaturalGas:HVAC"],
            loop_cooling_kwh=float(loop_cool.sum() / J_PER_KWH),
            loop_fan_kwh=float(loop_fan.sum() / J_PER_KWH),
            step_hours=STEP_MINUTES / 60,
            sim_seconds=wall,
        )
        return SimulationResult(
            records=records,
            kpis=kpis,
            zone_kpis=zone_kpis,
            meters=meter_totals,
            wall_s=wall,
            warnings=warnings,
            out_dir=out_dir if self.keep_output else None,
            hvac_timesteps=ctx["hvac_steps"],
        )

    def _records(self, t0, step_delta, env, rec, loop_cool, loop_fan, actuated: bool) -> pd.DataFrame:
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
            }
        )
        if actuated:
            frame["commanded_action"] = rec["action"].ravel()
        return frame


def _reheat_variable(coil_type: str) -> str:
    if coil_type == "Coil:Heating:Electric":
        return "Heating Coil Electricity Energy"
    if coil_type in ("Coil:Heating:Fuel", "Coil:Heating:Gas"):
        return "Heating Coil NaturalGas Energy"
    return "Heating Coil Heating Energy"  # hot water / steam: thermal energy delivered


def _cooling_variable(coil_type: str) -> str:
    if "DX" in coil_type:
        return "Cooling Coil Electricity Energy"
    return "Cooling Coil Total Cooling Energy"
