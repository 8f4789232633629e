"""Run an exported package against the building's live points: ``bsel deploy`` (docs/DEPLOY.md).

The runtime path needs numpy and onnxruntime only (no torch): :func:`load_package` checks the zip,
:class:`DeployRuntime` reads the points, runs each zone's policy and writes its VAV minimum air-flow fraction
within the safety rules (:mod:`bsel.runtime.safety`), through a transport (:mod:`bsel.runtime.csv_folder`, or
BACnet/IP in :mod:`bsel.runtime.bacnet` with the extra ``bsel[bacnet]``). :func:`deploy` is the command's entry;
:mod:`bsel.runtime.rehearsal` rehearses a deployment in the building model.
"""

from bsel.runtime.csv_folder import CsvBuilding, CsvFolderTransport
from bsel.runtime.loop import DeployConfig, DeployRuntime, StepReport, ZoneStep, deploy, run_loop
from bsel.runtime.package import DeployPackage, PolicyFailure, ZonePackage, load_package
from bsel.runtime.points import Reading
from bsel.runtime.safety import SafetyConfig
from bsel.runtime.transports import Transport

__all__ = [
    "CsvBuilding",
    "CsvFolderTransport",
    "DeployConfig",
    "DeployPackage",
    "DeployRuntime",
    "PolicyFailure",
    "Reading",
    "SafetyConfig",
    "StepReport",
    "Transport",
    "ZonePackage",
    "ZoneStep",
    "deploy",
    "load_package",
    "run_loop",
]
