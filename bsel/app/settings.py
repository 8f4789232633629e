"""Where the app finds its inputs and writes its outputs, and how large an upload may be.

The app (not the library) reads these from the environment once per script run, so that tests and deployments
can point it at another policy library, results store or temporary folder:

===================  ====================================  ==========================================
variable             default                               meaning
===================  ====================================  ==========================================
BSEL_LIBRARY_DIR     ``policy_library/`` of the checkout   the policy library to select from
BSEL_STORE           ``results/bsel.duckdb``               the DuckDB results store
BSEL_APP_TMP         the system temporary folder           where per-session upload folders are made
BSEL_MAX_CSV_MB      50                                    largest accepted log CSV
BSEL_MAX_MODEL_MB    20                                    largest accepted IDF/epJSON or EPW
BSEL_RAY_ADDRESS     ``RAY_ADDRESS``, else none            a running Ray cluster the app's simulation jobs
                                                           run on (``host:port`` of ``ray start --head``);
                                                           none: local processes
===================  ====================================  ==========================================
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

__all__ = ["REPO_ROOT", "SAMPLE_LOGS", "AppSettings"]

#: The checkout's root (``app.py``, ``sample_logs/``, ``results/``).
REPO_ROOT = Path(__file__).resolve().parents[2]
#: The bundled sample log of each bundled target building.
SAMPLE_LOGS: dict[str, Path] = {
    "B_Denver": REPO_ROOT / "sample_logs" / "B_Denver_jan.csv",
    "B_SF": REPO_ROOT / "sample_logs" / "B_SF_jan.csv",
    "C": REPO_ROOT / "sample_logs" / "C_jan.csv",
}


def _float_env(name: str, default: float) -> float:
    try:
        value = float(os.environ.get(name, default))
    except ValueError:
        return default
    return value if value > 0 else default


@dataclass(frozen=True)
class AppSettings:
    """Locations and limits of one app process.

    Attributes
    ----------
    library_dir : a policy library folder that replaces the shipped sets (``BSEL_LIBRARY_DIR``; read only), or
        None: the sets of :mod:`bsel.policies.sets`, chosen on the Selection page.
    store_path : the DuckDB results store.
    tmp_root : parent of the per-session upload folders.
    max_csv_mb : largest accepted log CSV, MB.
    max_model_mb : largest accepted model (IDF/epJSON) or weather file (EPW), MB.
    ray_address : the Ray cluster the simulation jobs run on (``None``: processes on this machine).
    """

    library_dir: Path | None
    store_path: Path
    tmp_root: Path
    max_csv_mb: float = 50.0
    max_model_mb: float = 20.0
    ray_address: str | None = None

    @classmethod
    def from_env(cls) -> AppSettings:
        return cls(
            library_dir=Path(os.environ["BSEL_LIBRARY_DIR"]) if os.environ.get("BSEL_LIBRARY_DIR") else None,
            store_path=Path(os.environ.get("BSEL_STORE") or (REPO_ROOT / "results" / "bsel.duckdb")),
            tmp_root=Path(os.environ.get("BSEL_APP_TMP") or tempfile.gettempdir()),
            max_csv_mb=_float_env("BSEL_MAX_CSV_MB", 50.0),
            max_model_mb=_float_env("BSEL_MAX_MODEL_MB", 20.0),
            ray_address=(os.environ.get("BSEL_RAY_ADDRESS") or os.environ.get("RAY_ADDRESS") or "").strip() or None,
        )

    def job_env(self) -> dict[str, str]:
        """Environment the job workers get on top of the app's: ``RAY_ADDRESS`` when a cluster is set (every
        simulation stage reads it, :func:`bsel.parallel.ray_init`)."""
        return {"RAY_ADDRESS": self.ray_address} if self.ray_address else {}

    @property
    def max_csv_bytes(self) -> int:
        return int(self.max_csv_mb * 1024 * 1024)

    @property
    def max_model_bytes(self) -> int:
        return int(self.max_model_mb * 1024 * 1024)
