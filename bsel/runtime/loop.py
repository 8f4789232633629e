"""The deployment runtime: each step it reads the zones' points, runs their policies and writes (or, in shadow
mode, only logs) each zone's VAV minimum air-flow fraction, within the safety rules of :mod:`bsel.runtime.safety`.

:class:`DeployRuntime` is synchronous: :meth:`DeployRuntime.step` does one step at a given time, so a harness
(e.g. :mod:`bsel.runtime.rehearsal`, a simulated building) can drive it in lockstep; :func:`run_loop` drives it
on the wall clock until a signal (SIGINT, SIGTERM) or a step count, and :func:`deploy` is the entry of
``bsel deploy``. Every exit path (a return, an exception, a signal) hands every zone back to the building's
controller (:meth:`DeployRuntime.close`).
"""

from __future__ import annotations

import datetime as dt
import math
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bsel.errors import InputError, TransportFailure
from bsel.runtime.log import RuntimeLog
from bsel.runtime.package import DeployPackage, PolicyFailure, load_package
from bsel.runtime.points import (
    BUILDING_MIN,
    LOG_POINTS,
    SITE,
    SITE_INPUTS,
    STATE_NAMES,
    ZONE_INPUTS,
    Reading,
    point_name,
)
from bsel.runtime.safety import SafetyConfig, ValueWatch, check_inputs, limit_setpoint
from bsel.runtime.transports import Transport

__all__ = ["DEFAULT_INTERVAL_S", "DeployConfig", "DeployRuntime", "StepReport", "ZoneStep", "deploy", "run_loop"]

#: The policies' control step: 15 minutes (``bsel.spaces.STEP_MINUTES``); a log at another interval is not a bsel
#: log.
DEFAULT_INTERVAL_S = 900.0
_INT_COLUMNS = frozenset({"hour", "occupied", "hvac_on"})


@dataclass(frozen=True)
class DeployConfig:
    """How the runtime runs.

    Attributes
    ----------
    shadow : only log what would be written; never write or release a point.
    interval_s : the control step in seconds (900: the policies' 15 minutes).
    safety : the safety limits.
    log_dir : the folder of the runtime's log files (:mod:`bsel.runtime.log`).
    """

    shadow: bool = False
    interval_s: float = DEFAULT_INTERVAL_S
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    log_dir: Path = Path("deploy-log")

    def __post_init__(self):
        if not self.interval_s > 0:
            raise InputError(f"interval_s must be > 0, got {self.interval_s}")


@dataclass(frozen=True)
class ZoneStep:
    """What the runtime did for one zone in one step.

    Attributes
    ----------
    zone : the zone.
    command : ``"write"``, ``"would-write"`` (shadow), ``"release"`` (handed back this step) or ``"building"``
        (the building's controller keeps the zone).
    setpoint : the value written or that would be written (``None`` otherwise).
    policy_action : the policy's own output (``None`` when it was not run).
    notes : what limited the setpoint, or why the zone is with the building's controller.
    """

    zone: str
    command: str
    setpoint: float | None
    policy_action: float | None
    notes: str


@dataclass(frozen=True)
class StepReport:
    """One step: its time, index and a :class:`ZoneStep` per zone."""

    timestamp: dt.datetime
    step: int
    zones: dict[str, ZoneStep]

    def setpoints(self) -> dict[str, float | None]:
        """Per zone the value written or that would be written (``None``: the building's controller has it)."""
        return {z: s.setpoint for z, s in self.zones.items()}


@dataclass
class _ZoneState:
    held: bool = False  # the runtime's command is in effect (live) or would be (shadow)
    last: float | None = None  # the runtime's previous setpoint while held
    good_steps: int = 0  # consecutive steps with good inputs
    handed_back: bool = False  # handed back once for bad inputs: resume only after good_steps
    failed: str | None = None  # a policy error: stays with the building
    pending: dict | None = None  # this step's log row, completed at the next step


class DeployRuntime:
    """The runtime of one package on one transport.

    Parameters
    ----------
    package : the checked package (:func:`bsel.runtime.load_package`).
    transport : the building's points (:class:`~bsel.runtime.transports.Transport`).
    config : shadow mode, interval, safety limits, log folder.
    """

    def __init__(self, package: DeployPackage, transport: Transport, config: DeployConfig | None = None):
        self.package = package
        self.transport = transport
        self.config = config or DeployConfig()
        self.log = RuntimeLog(self.config.log_dir)
        self.zones = list(package.zones)
        self.n_steps = 0
        self.closed = False
        self._state = {z: _ZoneState() for z in self.zones}
        self._started = False
        self._last_now: dt.datetime | None = None
        self._watch = ValueWatch()  # since when each point holds its value (the frozen-value rule)
        self._held: dict[str, tuple[float, str]] = {}
        self._inputs = {
            z: [point_name(SITE, n) for n in SITE_INPUTS]
            + [point_name(z, n) for n in ZONE_INPUTS]
            + ([point_name(z, BUILDING_MIN)] if package.zones[z].floor is None else [])
            for z in self.zones
        }
        optional = [point_name(z, n) for z in self.zones for n in LOG_POINTS]
        optional += [point_name(z, BUILDING_MIN) for z in self.zones if package.zones[z].floor is not None]
        self._names = list(dict.fromkeys([n for z in self.zones for n in self._inputs[z]] + optional))

    @property
    def mode(self) -> str:
        return "shadow" if self.config.shadow else "live"

    # -- one step --------------------------------------------------------------------------------------------
    def start(self, now: dt.datetime) -> None:
        """Record the start and, live, release every zone first (a command a previous run may have left)."""
        if self._started:
            return
        self._started = True
        pkg = self.package
        self.log.event(
            now,
            "",
            "start",
            detail=f"{self.mode}; package {pkg.path.name} (building {pkg.building}, validated {pkg.validated}); "
            f"transport {self.transport.name}; zones {', '.join(self.zones)}; interval {self.config.interval_s:g} s; "
            f"{self.config.safety}",
        )
        if self.config.interval_s != DEFAULT_INTERVAL_S:
            self.log.event(now, "", "note", detail="the interval is not 15 minutes: log.csv is not a bsel log")
        if not self.config.shadow:
            for zone in self.zones:
                self._release(zone, now, "start: clear any earlier command")
            self._flush(now)

    def step(self, now: dt.datetime) -> StepReport:
        """Read, decide and write for every zone at time ``now`` (local standard time, naive)."""
        if self.closed:
            raise RuntimeError("the runtime is closed")
        self.start(now)
        if self._last_now is not None and now <= self._last_now:
            raise InputError(f"step time {now} is not after the previous step's {self._last_now}")
        try:
            readings = self.transport.read(self._names, now)
        except TransportFailure as exc:
            self.log.event(now, "", "transport-failure", detail=f"read: {exc}")
            readings = dict.fromkeys(self._names)
        for problem in getattr(self.transport, "problems", []) or []:
            self.log.event(now, "", "bad-point", detail=problem)
        self.log.reads(now, readings)
        self._held = self._watch.update(readings, now)
        self._complete_rows(readings, now)
        out: dict[str, ZoneStep] = {}
        for zone in self.zones:
            out[zone] = self._zone_step(zone, readings, now)
        self._flush(now)
        status = {
            "step": self.n_steps,
            "mode": self.mode,
            "held": [z for z in self.zones if self._state[z].held],
            "building": [z for z in self.zones if not self._state[z].held],
        }
        try:
            self.transport.heartbeat(now, status)
        except TransportFailure as exc:
            self.log.event(now, "", "transport-failure", detail=f"heartbeat: {exc}")
        self.log.event(now, "", "heartbeat", detail=f"step {self.n_steps}; holds {', '.join(status['held']) or '-'}")
        self._last_now = now
        self.n_steps += 1
        return StepReport(now, self.n_steps - 1, out)

    def _zone_step(self, zone: str, readings: dict[str, Reading | None], now: dt.datetime) -> ZoneStep:
        st = self._state[zone]
        entry = self.package.zones[zone]
        safety = self.config.safety
        reasons = getattr(self.transport, "reasons", None)
        values, problems = check_inputs(
            {n: readings.get(n) for n in self._inputs[zone]}, now, self.config.interval_s, safety, reasons, self._held
        )
        row = {"timestamp": now, "zone": zone, "hour": now.hour, "x_mode": self.mode, "x_policy_id": entry.policy_id}
        for n in SITE_INPUTS:
            row[n] = values.get(point_name(SITE, n))
        for n in ZONE_INPUTS:
            row[n] = values.get(point_name(zone, n))
        st.pending = row

        def back(reason: str) -> ZoneStep:
            if st.held:
                self._release(zone, now, reason)
                st.held, st.last = False, None
                command = "release"
            else:
                command = "building"
            row.update(x_command=command, x_notes=reason)
            return ZoneStep(zone, command, None, None, reason)

        if st.failed is not None:
            return back(st.failed)
        if problems:
            st.good_steps = 0
            if st.held:
                st.handed_back = True
            return back("; ".join(problems))
        st.good_steps += 1
        if st.handed_back and not st.held and st.good_steps < safety.resume_after_steps:
            return back(f"inputs good for {st.good_steps} of {safety.resume_after_steps} steps before taking it again")
        obs = np.array(
            [
                values[point_name(SITE, "outdoor_temp_c")],
                values[point_name(SITE, "direct_solar_w_m2")],
                float(now.hour),
                values[point_name(zone, "zone_rh_pct")],
                values[point_name(zone, "zone_temp_c")],
                values[point_name(zone, "occupied")],
            ]
        )
        assert len(obs) == len(STATE_NAMES)
        try:
            proposed = self.package.action(zone, obs)
        except PolicyFailure as exc:
            st.failed = f"policy error: {exc}"
            self.log.event(now, zone, "policy-error", detail=str(exc))
            return back(st.failed)
        own_min = point_name(zone, BUILDING_MIN)
        if entry.floor is None:
            floor = values[own_min]
        else:  # the building's own minimum of the step, where it publishes a usable one, may lift the floor
            extra, _ = check_inputs({own_min: readings.get(own_min)}, now, self.config.interval_s, safety)
            floor = max([entry.floor, *extra.values()])
        box_low, box_high = safety.limits(zone)
        low, high = max(box_low, self.package.action_low), min(box_high, self.package.action_high)
        value, notes = limit_setpoint(
            proposed,
            low=low,
            high=high,
            floor=floor,
            last=st.last if st.held else None,
            max_step_change=safety.max_step_change,
        )
        row["x_policy_action"] = proposed
        if value is None:
            return back("; ".join(notes))
        taking = not st.held
        st.held, st.last, st.handed_back = True, value, False
        text = ", ".join(notes)
        if taking:
            self.log.event(now, zone, "take", value, f"policy {entry.policy_id}")
        if self.config.shadow:
            command = "would-write"
            self.log.event(now, zone, "would-write", value, text)
        else:
            command = "write"
            try:
                self.transport.write(zone, value, now)
            except TransportFailure as exc:
                st.held = True  # make sure the release below is attempted
                st.handed_back = True
                self.log.event(now, zone, "transport-failure", value, f"write: {exc}")
                return back(f"write failed: {exc}")
            self.log.event(now, zone, "write", value, text)
        row.update(x_command=command, x_setpoint=value, x_notes=text)
        return ZoneStep(zone, command, value, proposed, text)

    def _release(self, zone: str, now: dt.datetime, reason: str) -> None:
        if self.config.shadow:
            self.log.event(now, zone, "would-release", detail=reason)
            return
        try:
            self.transport.release(zone, now)
            self.log.event(now, zone, "release", detail=reason)
        except TransportFailure as exc:
            self.log.event(now, zone, "transport-failure", detail=f"release ({reason}): {exc}")

    def _flush(self, now: dt.datetime) -> None:
        if self.config.shadow:
            return
        try:
            self.transport.flush(now)
        except TransportFailure as exc:
            self.log.event(now, "", "transport-failure", detail=f"flush: {exc}")

    def _complete_rows(self, readings: dict[str, Reading | None], now: dt.datetime) -> None:
        """Complete the previous step's rows with the log points measured since that step began, and write them."""
        if all(self._state[z].pending is None for z in self.zones):
            return
        if self.log.columns is None:  # fixed by the first step whose log points arrive, the second one
            present = [n for n in LOG_POINTS if any(readings.get(point_name(z, n)) is not None for z in self.zones)]
            absent = self.log.choose_columns(present)
            if absent:
                self.log.event(
                    now,
                    "",
                    "log-columns-absent",
                    detail="the building publishes no point for the required log "
                    f"columns {', '.join(absent)}: log.csv leaves them out, so it is not yet selection input",
                )
        for zone in self.zones:
            row = self._state[zone].pending
            if row is None:
                continue
            started = row["timestamp"]
            for n in LOG_POINTS:
                r = readings.get(point_name(zone, n))
                if r is not None and started < r.timestamp <= now and math.isfinite(r.value):
                    row[n] = r.value
            self._write_row(row)
            self._state[zone].pending = None

    def _write_row(self, row: dict) -> None:
        out = dict(row)
        out["timestamp"] = f"{row['timestamp']:%Y-%m-%d %H:%M}"
        for c in _INT_COLUMNS:
            if out.get(c) is not None:
                out[c] = int(round(float(out[c])))
        self.log.row(out)

    # -- exit ------------------------------------------------------------------------------------------------
    def close(self, now: dt.datetime | None = None, reason: str = "exit") -> None:
        """Hand every zone back (live: release each at the transport), log the stop and close the transport."""
        if self.closed:
            return
        now = now or local_standard_time()
        self.closed = True
        try:
            for zone in self.zones:
                self._release(zone, now, f"stop: {reason}")
                self._state[zone].held = False
            self._flush(now)
            try:
                self.transport.heartbeat(now, {"step": self.n_steps, "mode": self.mode, "stopped": reason})
            except TransportFailure as exc:
                self.log.event(now, "", "transport-failure", detail=f"heartbeat: {exc}")
            self.log.event(now, "", "stop", detail=reason)
        finally:
            try:
                self.transport.close()
            finally:
                self.log.close()

    def __enter__(self) -> DeployRuntime:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(reason="exit" if exc is None else f"error: {exc_type.__name__}: {exc}")


def local_standard_time() -> dt.datetime:
    """Now in local *standard* time (no daylight-saving shift), naive, as the bsel log format wants."""
    utc = dt.datetime.now(dt.UTC).replace(tzinfo=None)
    return utc - dt.timedelta(seconds=time.timezone)


def _next_boundary(now: dt.datetime, interval_s: float) -> dt.datetime:
    midnight = now.replace(hour=0, minute=0, second=0, microsecond=0)
    elapsed = (now - midnight).total_seconds()
    return midnight + dt.timedelta(seconds=(math.floor(elapsed / interval_s) + 1) * interval_s)


def run_loop(
    runtime: DeployRuntime,
    *,
    steps: int | None = None,
    stop: threading.Event | None = None,
    clock: Callable[[], dt.datetime] = local_standard_time,
    handle_signals: bool = True,
) -> int:
    """Run ``runtime`` on the clock until ``steps`` steps, ``stop`` is set, or SIGINT/SIGTERM; every zone is handed
    back on the way out. Returns the number of steps run.

    Steps start on the multiples of the interval since midnight (the quarter hours for 15 minutes), the first at
    the next one, so the log's steps are regular. A step that overruns the next start skips it (an event says so).
    """
    stop = stop or threading.Event()
    previous: dict[int, object] = {}
    reason = {"why": "end of the requested steps"}
    interval = runtime.config.interval_s

    def on_signal(signum, _frame):
        reason["why"] = f"signal {signal.Signals(signum).name}"
        stop.set()

    def wait_until(target: dt.datetime) -> None:
        while not stop.is_set():
            left = (target - clock()).total_seconds()
            if left <= 0:
                return
            stop.wait(min(left, 1.0))

    if handle_signals and threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
    done = 0
    try:
        target = _next_boundary(clock(), interval)
        runtime.log.event(clock(), "", "waiting", detail=f"first step at {target:%Y-%m-%d %H:%M:%S}")
        while not stop.is_set() and (steps is None or done < steps):
            wait_until(target)
            if stop.is_set():
                break
            runtime.step(target)
            done += 1
            following = _next_boundary(target, interval)
            late = clock()
            if late >= following:
                skipped = _next_boundary(late, interval)
                runtime.log.event(
                    late, "", "overrun", detail=f"the step of {target} ran past {following}; next {skipped}"
                )
                following = skipped
            target = following
        if stop.is_set() and reason["why"] == "end of the requested steps":
            reason["why"] = "stopped"
    except BaseException as exc:
        reason["why"] = f"error: {type(exc).__name__}: {exc}"
        raise
    finally:
        runtime.close(reason=reason["why"])
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return done


def deploy(
    package: str | Path,
    *,
    transport: str = "csv",
    folder: str | Path | None = None,
    bacnet_map: str | Path | None = None,
    shadow: bool = False,
    zones: Sequence[str] | None = None,
    interval_s: float = DEFAULT_INTERVAL_S,
    log_dir: str | Path | None = None,
    steps: int | None = None,
    safety: SafetyConfig | None = None,
) -> int:
    """``bsel deploy``: run an exported package against the building until SIGINT/SIGTERM (or ``steps`` steps).

    Parameters
    ----------
    package : the zip written by ``bsel export``.
    transport : ``"csv"`` (a folder shared with the building side) or ``"bacnet"`` (BACnet/IP, ``bsel[bacnet]``).
    folder : the CSV folder (``transport="csv"``).
    bacnet_map : the JSON point map (``transport="bacnet"``; :class:`bsel.runtime.bacnet.BacnetPointMap`).
    shadow : only log what would be written.
    zones : control only these zones of the package (default: all).
    interval_s : the control step (seconds; 900 by default, the policies' step).
    log_dir : the runtime's log folder (default: ``<folder>/log`` for CSV, ``deploy-log`` otherwise).
    steps : stop after this many steps (default: run until a signal).
    safety : the safety limits (default :class:`SafetyConfig`).

    Returns
    -------
    The number of steps run.
    """
    pkg = load_package(package, zones)
    if transport == "csv":
        if folder is None:
            raise InputError("the csv transport needs --folder")
        from bsel.runtime.csv_folder import CsvFolderTransport

        link: Transport = CsvFolderTransport(folder)
        default_log = Path(folder) / "log"
    elif transport == "bacnet":
        if bacnet_map is None:
            raise InputError("the bacnet transport needs --bacnet-map")
        from bsel.runtime.bacnet import BacnetPointMap, BacnetTransport

        link = BacnetTransport(BacnetPointMap.from_json(bacnet_map))
        default_log = Path("deploy-log")
    else:
        raise InputError(f"transport must be 'csv' or 'bacnet', got {transport!r}")
    config = DeployConfig(
        shadow=shadow,
        interval_s=float(interval_s),
        safety=safety or SafetyConfig(),
        log_dir=Path(log_dir) if log_dir is not None else default_log,
    )
    runtime = DeployRuntime(pkg, link, config)
    return run_loop(runtime, steps=steps)
