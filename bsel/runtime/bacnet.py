"""The BACnet/IP transport (the optional extra ``bsel[bacnet]``, on bacpypes3).

The runtime is a small BACnet device of its own (``local`` address, ``device_instance``) that reads the points'
``present-value`` from the building's controller (``device``) and commands each zone's minimum-flow setpoint
(a commandable object, e.g. an analog value) at one priority of its priority array (8 by default, below the
manual-operator priorities 1-7). A hand-back *relinquishes* the command: it writes null at that priority, so the
object falls back to the next command in its priority array or to its relinquish default, the building's own
control.

BACnet values carry no measurement time: a reading is stamped with the time the runtime read it, so a point
that cannot be read (timeout, an error reply) is *missing*, and one whose ``status-flags`` say ``fault`` or
``out-of-service`` is refused as missing too. The point map is JSON (:class:`BacnetPointMap`)::

    {
      "device": "192.168.1.20:47808",
      "local": "192.168.1.50/24:47808",
      "device_instance": 599,
      "priority": 8,
      "timeout_s": 3.0,
      "points": {"site/outdoor_temp_c": "analog-input,1", "Core_mid/zone_temp_c": "analog-input,11", ...},
      "setpoints": {"Core_mid": "analog-value,101", ...},
      "heartbeat": "analog-value,900"
    }

``heartbeat`` (optional): an analog value the runtime writes its step count to every step, for the building's
watchdog.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import json
import os
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bsel.errors import InputError, TransportFailure
from bsel.runtime.points import Reading

__all__ = ["BacnetPointMap", "BacnetTransport"]

_STATUS_FAULT, _STATUS_OUT_OF_SERVICE = 1, 3


@dataclass(frozen=True)
class BacnetPointMap:
    """Where the runtime finds each point and setpoint on BACnet/IP (module docstring).

    Attributes
    ----------
    device : the building controller's address, ``"host:port"``.
    local : the runtime's own address and mask, ``"host/prefix:port"``.
    device_instance : the runtime's own device instance.
    priority : the priority the setpoints are commanded (and relinquished) at, 1-16.
    timeout_s : how long one read or write may take before the point counts as missing (the write as failed).
    points : point name (``site/<name>``, ``<zone>/<name>``) -> object identifier (``"analog-input,1"``).
    setpoints : zone -> the commandable object of its minimum-flow setpoint (fraction 0-1).
    heartbeat : optional object the step count is written to every step.
    """

    device: str
    local: str
    device_instance: int = 599
    priority: int = 8
    timeout_s: float = 3.0
    points: Mapping[str, str] = field(default_factory=dict)
    setpoints: Mapping[str, str] = field(default_factory=dict)
    heartbeat: str | None = None

    def __post_init__(self):
        if not 1 <= int(self.priority) <= 16:
            raise InputError(f"BACnet point map, field priority: expected 1-16, got {self.priority}")
        if not self.timeout_s > 0:
            raise InputError(f"BACnet point map, field timeout_s: expected > 0, got {self.timeout_s}")
        if not self.setpoints:
            raise InputError("BACnet point map, field setpoints: expected at least one zone's setpoint object")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "BACnet point map") -> BacnetPointMap:
        known = {"device", "local", "device_instance", "priority", "timeout_s", "points", "setpoints", "heartbeat"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"{source}: unknown fields {', '.join(unknown)}; expected {', '.join(sorted(known))}")
        for key in ("device", "local"):
            if not isinstance(data.get(key), str):
                raise InputError(f"{source}, field {key}: expected an address string, got {data.get(key)!r}")
        return cls(**{k: v for k, v in data.items() if k in known})

    @classmethod
    def from_json(cls, path: str | os.PathLike[str]) -> BacnetPointMap:
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"{path}: cannot read the BACnet point map ({exc})") from exc
        if not isinstance(data, Mapping):
            raise InputError(f"{path}: expected a JSON object")
        return cls.from_dict(data, str(path))


def _setpoint_of(mapping: Mapping[str, str], zone: str) -> str | None:
    for name, obj in mapping.items():
        if name.lower() == zone.lower():
            return obj
    return None


class BacnetTransport:
    """The runtime's BACnet/IP side: a local device on ``point_map.local`` talking to ``point_map.device``.

    bacpypes3 is asynchronous; the transport runs its event loop in a background thread and offers the runtime
    the synchronous :class:`~bsel.runtime.transports.Transport` methods.
    """

    name = "bacnet"

    def __init__(self, point_map: BacnetPointMap):
        try:
            import bacpypes3  # noqa: F401
        except ImportError as exc:
            raise InputError("the BACnet transport needs the optional extra: pip install 'bsel[bacnet]'") from exc
        self.map = point_map
        #: the last read's problems, and per point why it is missing (timeout, error reply, status flags)
        self.problems: list[str] = []
        self.reasons: dict[str, str] = {}
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="bsel-bacnet", daemon=True)
        self._thread.start()
        try:
            self._app = self._call(self._start())
        except (OSError, ValueError, RuntimeError) as exc:
            self._stop_loop()
            raise TransportFailure(f"cannot start the BACnet device on {point_map.local}: {exc}") from exc
        except BaseException:
            self._stop_loop()
            raise

    # -- plumbing ------------------------------------------------------------------------------------------
    def _call(self, coro, timeout: float | None = None):
        future = asyncio.run_coroutine_threadsafe(coro, self._loop)
        return future.result(timeout if timeout is not None else 4 * self.map.timeout_s + 10)

    async def _start(self):
        from bacpypes3.app import Application
        from bacpypes3.local.device import DeviceObject
        from bacpypes3.local.networkport import NetworkPortObject
        from bacpypes3.pdu import Address

        self._address = Address(self.map.device)
        device = DeviceObject(
            objectIdentifier=("device", int(self.map.device_instance)),
            objectName=f"bsel-deploy-{self.map.device_instance}",
            vendorIdentifier=999,
        )
        port = NetworkPortObject(self.map.local, objectIdentifier=("network-port", 1), objectName="NetworkPort-1")
        return Application.from_object_list([device, port])

    async def _request(self, what: str, coro):
        from bacpypes3.apdu import ErrorRejectAbortNack

        try:
            result = await asyncio.wait_for(coro, self.map.timeout_s)
        except TimeoutError:
            raise TransportFailure(f"{what}: no answer from {self.map.device} in {self.map.timeout_s:g} s") from None
        except ErrorRejectAbortNack as exc:
            raise TransportFailure(f"{what}: {self.map.device} answered {exc}") from None
        except (OSError, ValueError, TypeError) as exc:
            raise TransportFailure(f"{what}: {exc}") from exc
        if isinstance(result, ErrorRejectAbortNack):
            raise TransportFailure(f"{what}: {self.map.device} answered {result}")
        return result

    # -- the Transport methods -----------------------------------------------------------------------------
    def read(self, names: Sequence[str], now: dt.datetime) -> dict[str, Reading | None]:
        from bacpypes3.primitivedata import ObjectIdentifier

        async def one(name: str) -> tuple[str, Reading | None, str | None]:
            obj = self.map.points.get(name)
            if obj is None:
                return name, None, None
            oid = ObjectIdentifier(obj)
            try:
                value = await self._request(
                    f"read {name} ({obj})", self._app.read_property(self._address, oid, "present-value")
                )
                flags = await self._request(
                    f"read {name} ({obj})", self._app.read_property(self._address, oid, "status-flags")
                )
            except TransportFailure as exc:
                return name, None, str(exc)
            bits = list(flags)
            if bits[_STATUS_FAULT] or bits[_STATUS_OUT_OF_SERVICE]:
                return name, None, f"{name} ({obj}): status flags {bits}: fault or out of service"
            try:
                return name, Reading(float(value), now), None
            except (TypeError, ValueError):
                return name, None, f"{name} ({obj}): present-value {value!r} is not a number"

        async def every():
            return await asyncio.gather(*(one(n) for n in names))

        results = self._call(every())
        self.problems = [p for _, _, p in results if p is not None]
        self.reasons = {name: p for name, _, p in results if p is not None}
        return {name: reading for name, reading, _ in results}

    def _command(self, zone: str, value, what: str) -> None:
        from bacpypes3.primitivedata import ObjectIdentifier

        obj = _setpoint_of(self.map.setpoints, zone)
        if obj is None:
            raise TransportFailure(f"{what} {zone}: the point map has no setpoint object for the zone")
        coro = self._app.write_property(
            self._address, ObjectIdentifier(obj), "present-value", value, priority=int(self.map.priority)
        )
        self._call(self._request(f"{what} {zone} ({obj})", coro))

    def write(self, zone: str, value: float, now: dt.datetime) -> None:
        from bacpypes3.primitivedata import Real

        self._command(zone, Real(float(value)), "write")

    def release(self, zone: str, now: dt.datetime) -> None:
        from bacpypes3.primitivedata import Null

        self._command(zone, Null(()), "release")

    def flush(self, now: dt.datetime) -> None:
        return None

    def heartbeat(self, now: dt.datetime, status: Mapping[str, Any]) -> None:
        if self.map.heartbeat is None:
            return
        from bacpypes3.primitivedata import ObjectIdentifier, Real

        coro = self._app.write_property(
            self._address, ObjectIdentifier(self.map.heartbeat), "present-value", Real(float(status.get("step", 0)))
        )
        self._call(self._request(f"heartbeat ({self.map.heartbeat})", coro))

    def close(self) -> None:
        async def shut() -> None:
            self._app.close()
            await asyncio.sleep(0)

        try:
            if getattr(self, "_app", None) is not None and self._loop.is_running():
                self._call(shut())
        finally:
            self._stop_loop()

    def _stop_loop(self) -> None:
        if self._loop.is_running():
            self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=10)
        if not self._loop.is_running():
            self._loop.close()
