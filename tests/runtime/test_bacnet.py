"""The BACnet/IP transport against a virtual BACnet device hosted by the test on 127.0.0.1 (free UDP ports).

The device holds analog values for the points and a commandable analog value per zone's setpoint
(relinquish default 0.3: the building's own minimum). The runtime commands at priority 8 and relinquishes
(null at priority 8) on a hand-back and on exit.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import socket
import threading

import pytest
from bacpypes3.app import Application
from bacpypes3.local.analog import AnalogValueObject, AnalogValueObjectCmd
from bacpypes3.local.device import DeviceObject
from bacpypes3.local.networkport import NetworkPortObject

from bsel.errors import InputError
from bsel.runtime import DeployConfig, DeployRuntime, load_package
from bsel.runtime.bacnet import BacnetPointMap, BacnetTransport

ZONES = ("Core_mid", "Perimeter_bot_ZN_1")
PRIORITY = 8
T0 = dt.datetime(2017, 1, 3, 9, 0)
STEP = dt.timedelta(minutes=15)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class VirtualDevice:
    """A BACnet/IP device with analog values, in its own event loop thread."""

    def __init__(self, port: int, values: dict[str, float], setpoints: tuple[str, ...]):
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.objects: dict[str, object] = {}
        self.ids: dict[str, str] = {}
        self.port = port
        self._values, self._setpoints = values, setpoints
        asyncio.run_coroutine_threadsafe(self._start(), self.loop).result(10)

    async def _start(self):
        objects = []
        for i, (name, value) in enumerate(self._values.items(), start=1):
            obj = AnalogValueObject(objectIdentifier=("analog-value", i), objectName=name, presentValue=value)
            objects.append(obj)
            self.objects[name], self.ids[name] = obj, f"analog-value,{i}"
        for i, zone in enumerate(self._setpoints, start=101):
            obj = AnalogValueObjectCmd(
                objectIdentifier=("analog-value", i),
                objectName=f"{zone} min flow",
                presentValue=0.3,
                relinquishDefault=0.3,
            )
            objects.append(obj)
            self.objects[zone], self.ids[zone] = obj, f"analog-value,{i}"
        device = DeviceObject(objectIdentifier=("device", 1001), objectName="virtual-bms", vendorIdentifier=999)
        port = NetworkPortObject(f"127.0.0.1/32:{self.port}", objectIdentifier=("network-port", 1), objectName="NP-1")
        self.app = Application.from_object_list([device, port, *objects])

    def set(self, name: str, **attrs) -> None:
        async def apply():
            for key, value in attrs.items():
                setattr(self.objects[name], key, value)

        asyncio.run_coroutine_threadsafe(apply(), self.loop).result(10)

    def slot(self, zone: str):
        """The zone setpoint's priority-array slot of the runtime's priority: a float, or None when null."""
        entry = self.objects[zone].priorityArray[PRIORITY - 1]
        return None if entry.null is not None else float(entry.real)

    def present(self, zone: str) -> float:
        return float(self.objects[zone].presentValue)

    def close(self):
        async def shut():
            self.app.close()

        asyncio.run_coroutine_threadsafe(shut(), self.loop).result(10)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(10)


@pytest.fixture
def device():
    values = {"site/outdoor_temp_c": 8.0, "site/direct_solar_w_m2": 150.0}
    for zone in ZONES:
        values |= {f"{zone}/zone_rh_pct": 35.0, f"{zone}/zone_temp_c": 21.0, f"{zone}/occupied": 1.0}
        values |= {f"{zone}/building_min_fraction": 0.3}
    dev = VirtualDevice(_free_udp_port(), values, ZONES)
    yield dev
    dev.close()


def _map(device: VirtualDevice, **extra) -> BacnetPointMap:
    return BacnetPointMap(
        device=f"127.0.0.1:{device.port}",
        local=f"127.0.0.1/32:{_free_udp_port()}",
        priority=PRIORITY,
        timeout_s=1.0,
        points={n: device.ids[n] for n in device.ids if "/" in n},
        setpoints={z: device.ids[z] for z in ZONES},
        **extra,
    )


def test_commands_at_priority_and_releases_on_hand_back_and_exit(device, package_zip, tmp_path):
    runtime = DeployRuntime(load_package(package_zip), BacnetTransport(_map(device)), DeployConfig(log_dir=tmp_path))
    with runtime:
        step = runtime.step(T0)
        for zone in ZONES:
            setpoint = step.zones[zone].setpoint
            assert step.zones[zone].command == "write" and setpoint > 0.3
            # BACnet REAL is float32: the slot holds the setpoint rounded to float32
            assert device.slot(zone) == pytest.approx(setpoint, abs=1e-7)
            assert device.present(zone) == pytest.approx(setpoint, abs=1e-7)
        # an out-of-service sensor: Core_mid goes back to the building (its slot null, relinquish default in effect)
        device.set("Core_mid/zone_temp_c", outOfService=True)
        step = runtime.step(T0 + STEP)
        assert step.zones["Core_mid"].command == "release" and "out of service" in step.zones["Core_mid"].notes
        assert device.slot("Core_mid") is None and device.present("Core_mid") == pytest.approx(0.3)
        assert device.slot("Perimeter_bot_ZN_1") is not None
        # an out-of-range value of the other zone
        device.set("Perimeter_bot_ZN_1/zone_rh_pct", presentValue=140.0)
        step = runtime.step(T0 + 2 * STEP)
        assert step.zones["Perimeter_bot_ZN_1"].command == "release" and "above the maximum 100" in (
            step.zones["Perimeter_bot_ZN_1"].notes
        )
        assert device.slot("Perimeter_bot_ZN_1") is None
        device.set("Perimeter_bot_ZN_1/zone_rh_pct", presentValue=35.0)
        for k in range(3, 7):  # four good steps: taken again (resume_after_steps)
            step = runtime.step(T0 + k * STEP)
        assert step.zones["Perimeter_bot_ZN_1"].command == "write" and device.slot("Perimeter_bot_ZN_1") is not None
    # on exit (the with block) every zone is relinquished
    assert device.slot("Core_mid") is None and device.slot("Perimeter_bot_ZN_1") is None
    assert device.present("Perimeter_bot_ZN_1") == pytest.approx(0.3)


def test_an_unreachable_device_leaves_the_zones_to_the_building(device, package_zip, tmp_path):
    point_map = _map(device)
    silent = BacnetPointMap(**{**point_map.__dict__, "device": f"127.0.0.1:{_free_udp_port()}", "timeout_s": 0.3})
    runtime = DeployRuntime(load_package(package_zip), BacnetTransport(silent), DeployConfig(log_dir=tmp_path))
    with runtime:
        step = runtime.step(T0)
    assert {s.command for s in step.zones.values()} == {"building"}
    assert "missing" in step.zones["Core_mid"].notes
    assert "no answer from" in (tmp_path / "events.csv").read_text()


def test_point_map_errors(tmp_path):
    with pytest.raises(InputError, match="field priority: expected 1-16"):
        BacnetPointMap(device="127.0.0.1:47808", local="127.0.0.1/32:47809", priority=17, setpoints={"a": "x"})
    with pytest.raises(InputError, match="unknown fields prio"):
        BacnetPointMap.from_dict({"device": "a", "local": "b", "prio": 8})
    (tmp_path / "map.json").write_text("{")
    with pytest.raises(InputError, match="cannot read the BACnet point map"):
        BacnetPointMap.from_json(tmp_path / "map.json")
