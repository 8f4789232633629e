"""What a transport is: the runtime's only way to the building's points.

A transport reads point values with their measurement times, writes a zone's minimum-flow setpoint, releases it
(hands the zone back to the building's own controller) and publishes a heartbeat. Two are provided:
:class:`bsel.runtime.csv_folder.CsvFolderTransport` (a folder of CSV files shared with the building side) and
:class:`bsel.runtime.bacnet.BacnetTransport` (BACnet/IP, the optional extra ``bsel[bacnet]``).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

from bsel.runtime.points import Reading

__all__ = ["Transport"]


@runtime_checkable
class Transport(Protocol):
    """The runtime's view of the building.

    A transport may also offer ``problems`` (the last read's problems, for the event log) and ``reasons`` (point
    name -> why it is missing), read after each :meth:`read`.

    Every method may raise :class:`bsel.errors.TransportFailure` when the building cannot be reached; the
    runtime then hands the zones back (as far as it can) and tries again at the next step.
    """

    #: short name for the logs (``"csv"``, ``"bacnet"``)
    name: str

    def read(self, names: Sequence[str], now: dt.datetime) -> dict[str, Reading | None]:
        """The latest reading of each point in ``names`` (``None``: the building has no value for it)."""
        ...

    def write(self, zone: str, value: float, now: dt.datetime) -> None:
        """Command the zone's VAV minimum air-flow fraction ``value``."""
        ...

    def release(self, zone: str, now: dt.datetime) -> None:
        """Hand the zone back to the building's controller (withdraw the runtime's command)."""
        ...

    def flush(self, now: dt.datetime) -> None:
        """Make this step's writes and releases visible to the building (a transport may write them at once)."""
        ...

    def heartbeat(self, now: dt.datetime, status: Mapping[str, Any]) -> None:
        """Tell the building the runtime is alive (``status``: step, mode, which zones it holds)."""
        ...

    def close(self) -> None:
        """Free the transport's resources (after the final releases)."""
        ...
