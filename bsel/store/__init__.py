"""The DuckDB results store: runs, KPIs, zone results, time series, ground truth and selections.

:class:`ResultsStore` owns the schema and all SQL; see :mod:`bsel.store.results` for the run life cycle and
the concurrency rules, and :mod:`bsel.store.schema` for the tables.
"""

from bsel.store.results import NotFoundError, ResultsStore, RunHandle, StoreError
from bsel.store.schema import SCHEMA_VERSION

__all__ = ["SCHEMA_VERSION", "NotFoundError", "ResultsStore", "RunHandle", "StoreError"]
