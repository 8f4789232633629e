"""The bundled building registry (A, B_Denver, B_SF, C) and custom models."""

from bsel.buildings.registry import (
    BUILDING_KEYS,
    DEFAULT_BUILDING,
    BuildingSpec,
    get_building,
    list_buildings,
    pyenergyplus_data_dir,
)

__all__ = [
    "BUILDING_KEYS",
    "DEFAULT_BUILDING",
    "BuildingSpec",
    "get_building",
    "list_buildings",
    "pyenergyplus_data_dir",
]
