"""EnergyPlus simulation: loading and patching models, the runner owning the EnergyPlus state, energy accounting,
KPIs."""

from bsel.sim.kpis import RunKPIs, compute_kpis
from bsel.sim.model import AirLoopInfo, BuildingModel, ModelError, ZoneInfo, load_model
from bsel.sim.patch import PatchedModel, PatchOptions, patch_model
from bsel.sim.runner import Controller, SimulationError, SimulationResult, SimulationRunner, SimulationTimeout, StepInfo
from bsel.sim.session import build_runner

__all__ = [
    "AirLoopInfo",
    "BuildingModel",
    "Controller",
    "ModelError",
    "PatchOptions",
    "PatchedModel",
    "RunKPIs",
    "SimulationError",
    "SimulationTimeout",
    "SimulationResult",
    "SimulationRunner",
    "StepInfo",
    "ZoneInfo",
    "build_runner",
    "compute_kpis",
    "load_model",
    "patch_model",
]
