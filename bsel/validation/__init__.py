"""Validation: the selected assignment simulated next to the building's own controller, the verdict by the
objective, the guard that hands zones whose policy does not help back to the default controller, the best fixed
fraction as a reference, and policy rotation."""

from bsel.validation.guard import guarded_assignment
from bsel.validation.records import (
    result_to_store,
    timeseries_frame,
    zone_frame,
    zone_frame_from_kpis,
)
from bsel.validation.validate import (
    COMFORT_KPIS,
    ENERGY_KPIS,
    REPORTED_KPIS,
    ValidationReport,
    kpi_change,
    validate,
    validate_many,
    verdict,
)

__all__ = [
    "COMFORT_KPIS",
    "ENERGY_KPIS",
    "REPORTED_KPIS",
    "ValidationReport",
    "guarded_assignment",
    "kpi_change",
    "result_to_store",
    "timeseries_frame",
    "validate",
    "validate_many",
    "verdict",
    "zone_frame",
    "zone_frame_from_kpis",
]
