"""Logs of the target building: the format (:mod:`~bsel.logs.schema`), loading and validation
(:mod:`~bsel.logs.loader`) and their errors (:mod:`~bsel.logs.errors`).

The public names of those modules are re-exported here; ``from bsel.logs import load_logs, to_arrays`` is the
usual entry point.
"""

from bsel.logs.credit_basis import zones_without_meter_credit
from bsel.logs.errors import (
    MAX_ISSUES,
    MAX_ISSUES_PER_CHECK,
    SHOWN_ISSUES,
    LogIssue,
    LogValidationError,
    TrendImportError,
    UnknownZoneError,
)
from bsel.logs.import_report import ColumnProvenance, GapRecord, ImportReport
from bsel.logs.importer import ImportConfig, ImportResult, import_trends
from bsel.logs.loader import (
    EXTENSION_PREFIX,
    MISSING_MARKERS,
    TIMESTAMP_FORMAT,
    LogTable,
    PathOrBuffer,
    ZoneArrays,
    check_logs,
    format_table_markdown,
    load_logs,
    to_arrays,
)
from bsel.logs.meters import SPREAD_RULES
from bsel.logs.pointmap import PointMap, point_map_template, read_point_map, suggest_points, write_point_map_template
from bsel.logs.schema import (
    ALL_COLUMNS,
    COLUMN_BY_NAME,
    COLUMNS,
    OPTIONAL_COLUMNS,
    REQUIRED_COLUMNS,
    SIM_YEAR,
    STATE_NAMES,
    STEP_MINUTES,
    STEPS_PER_HOUR,
    Column,
)

__all__ = [
    # schema
    "ALL_COLUMNS",
    "COLUMNS",
    "COLUMN_BY_NAME",
    "Column",
    "OPTIONAL_COLUMNS",
    "REQUIRED_COLUMNS",
    "SIM_YEAR",
    "STATE_NAMES",
    "STEPS_PER_HOUR",
    "STEP_MINUTES",
    # errors
    "LogIssue",
    "LogValidationError",
    "MAX_ISSUES",
    "MAX_ISSUES_PER_CHECK",
    "SHOWN_ISSUES",
    "UnknownZoneError",
    # loader
    "EXTENSION_PREFIX",
    "LogTable",
    "MISSING_MARKERS",
    "PathOrBuffer",
    "TIMESTAMP_FORMAT",
    "ZoneArrays",
    "check_logs",
    "format_table_markdown",
    "load_logs",
    "to_arrays",
    # import of BMS trend exports
    "ColumnProvenance",
    "GapRecord",
    "ImportConfig",
    "ImportReport",
    "ImportResult",
    "PointMap",
    "TrendImportError",
    "import_trends",
    "point_map_template",
    "read_point_map",
    "suggest_points",
    "write_point_map_template",
    # meters of an import: how coarse ones are spread, which zones have no meter-based credit
    "SPREAD_RULES",
    "zones_without_meter_credit",
    # generation: bsel.logs.generate adds "generate_logs" (import and name) here
]
