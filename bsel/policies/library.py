"""The on-disk policy library (METHOD.md 2): safetensors + CSV + JSON, never pickle.

Layout of a library directory (default ``policy_library/`` at the repository root)::

    library.json                 format version, state names/units, action range, and per run the command and
                                 git commit that produced it
    manifest.csv                 one row per policy (:data:`MANIFEST_COLUMNS` first, extra columns kept)
    weights/<run_id>.safetensors stacked tensors of the run's policies (keys of PolicyBank.to_state_dict) and
                                 metadata strings (format, run_id, policy ids as JSON)
    states/<run_id>.safetensors  ``states``: visited-state samples ``[n_policies_in_run, S, 6]`` float32

One *run* trains several policies at once (e.g. every zone for one variant, diversity weight and seed);
:func:`save_run` writes or replaces one run. Files are written to a temporary name and moved into place with
``os.replace``, weights and states before the manifest, under an exclusive lock on ``<dir>/.lock``, so that
concurrent writers and crashed runs never leave the manifest pointing to a missing or half-written file.
"""

from __future__ import annotations

import contextlib
import copy
import fcntl
import functools
import hashlib
import json
import math
import os
import re
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from bsel.errors import LibraryFormatError
from bsel.policies.bank import CLIPPED_KEY, STACKED_KEYS, PolicyBank
from bsel.policies.network import ZonePolicy
from bsel.provenance import git_commit as current_commit
from bsel.spaces import ACTION_HIGH, ACTION_LOW, STATE_DIM, STATE_NAMES, STATE_UNITS

__all__ = [
    "DEFAULT_LIBRARY_DIR",
    "LIBRARY_FORMAT_VERSION",
    "MANIFEST_COLUMNS",
    "LibraryError",
    "PolicyLibrary",
    "save_run",
]

#: Version of the on-disk format written to ``library.json``; loading refuses other versions.
LIBRARY_FORMAT_VERSION = 1
#: ``policy_library/`` at the repository root.
DEFAULT_LIBRARY_DIR = Path(__file__).resolve().parents[2] / "policy_library"
#: Manifest columns, in order. Energies in kWh, discomfort in K*h over the evaluation period; NaN until
#: evaluated.
MANIFEST_COLUMNS: tuple[str, ...] = (
    "policy_id",
    "zone",
    "variant",
    "diversity_weight",
    "seed",
    "episodes",
    "final_return",
    "run_id",
    "weights_file",
    "index_in_file",
    "source_hvac_kwh",
    "source_discomfort_kh",
    "default_hvac_kwh",
    "default_discomfort_kh",
)
_REQUIRED_ROW_KEYS = ("zone", "variant", "diversity_weight", "seed", "episodes", "final_return")
_OPTIONAL_FLOAT_KEYS = (
    "source_hvac_kwh",
    "source_discomfort_kh",
    "default_hvac_kwh",
    "default_discomfort_kh",
)
_STR_COLUMNS = {"policy_id": str, "zone": str, "variant": str, "run_id": str, "weights_file": str}
_RUN_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.=+-]*$")
_WEIGHTS_FORMAT = "bsel-policy-bank"
_STATES_FORMAT = "bsel-visited-states"


class LibraryError(LibraryFormatError):
    """A policy library is missing, corrupt or inconsistent; the message names the file."""


# -- writing -------------------------------------------------------------------------------------------------
@contextlib.contextmanager
def _locked(directory: Path) -> Iterator[None]:
    with open(directory / ".lock", "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _atomic_write(path: Path, write) -> None:
    """``write(tmp_path)`` then ``os.replace(tmp_path, path)``; the temporary file is removed on failure."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _read_json(path: Path) -> dict[str, Any]:
    try:
        with open(path, encoding="utf-8") as fh:
            info = json.load(fh)
    except FileNotFoundError:
        raise LibraryError(f"policy library file missing: {path}") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise LibraryError(f"cannot read policy library file {path}: {exc}") from exc
    if not isinstance(info, dict):
        raise LibraryError(f"policy library file {path} is not a JSON object")
    return info


def _new_info() -> dict[str, Any]:
    return {
        "format": "bsel-policy-library",
        "format_version": LIBRARY_FORMAT_VERSION,
        "state_names": list(STATE_NAMES),
        "state_units": dict(STATE_UNITS),
        "action": {
            "name": "vav_min_flow_fraction",
            "low": ACTION_LOW,
            "high": ACTION_HIGH,
            "squashing": "low + (high - low) * sigmoid(x)",
            "clipped_squashing": (
                "low + (high - low) * (clip(x, -1, 1) + 1) / 2, for the policies whose weights file marks them "
                f"in its {CLIPPED_KEY!r} tensor"
            ),
        },
        "runs": {},
    }


def _read_manifest(path: Path) -> pd.DataFrame:
    try:
        df = pd.read_csv(path, dtype=_STR_COLUMNS, keep_default_na=True)
    except FileNotFoundError:
        raise LibraryError(f"policy library file missing: {path}") from None
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise LibraryError(f"cannot read policy library manifest {path}: {exc}") from exc
    missing = [c for c in MANIFEST_COLUMNS if c not in df.columns]
    if missing:
        raise LibraryError(f"policy library manifest {path} lacks columns {missing}")
    return df


def save_run(
    library_dir: str | os.PathLike,
    run_id: str,
    policies: Sequence[ZonePolicy],
    rows: Sequence[dict[str, Any]],
    visited_states: np.ndarray,
    *,
    command: str | None = None,
    git_commit: str | None = None,
    config: dict[str, Any] | None = None,
) -> list[str]:
    """Write (or replace) one training run in a library, atomically.

    Parameters
    ----------
    library_dir : path
        The library directory (created if missing).
    run_id : str
        Run name, used as file name: letters, digits and ``_ . = + -``.
    policies : sequence of ZonePolicy, length n
        Trained policies with frozen observation statistics.
    rows : sequence of dict, length n
        Metadata per policy: ``zone, variant, diversity_weight, seed, episodes, final_return`` required;
        ``policy_id`` (default ``"<run_id>/<i>"``), ``source_hvac_kwh, source_discomfort_kh, default_hvac_kwh,
        default_discomfort_kh`` (default NaN) and any extra scalar columns optional. ``run_id``,
        ``weights_file`` and ``index_in_file`` are filled in.
    visited_states : array ``[n, S, 6]``
        Samples of the states each policy visited in training (state order of :mod:`bsel.spaces`).
    command : str, optional
        The command line that produced the run (recorded in ``library.json``; the library never reads argv).
    git_commit : str, optional
        Commit of the code; detected with ``git rev-parse HEAD`` when not given.
    config : dict, optional
        JSON-serialisable training configuration, recorded in ``library.json``.

    Returns
    -------
    list of str
        The run's policy ids, in order.
    """
    directory = Path(library_dir)
    n = len(policies)
    if not _RUN_ID.match(run_id):
        raise ValueError(f"run_id {run_id!r} must match {_RUN_ID.pattern}")
    if n == 0:
        raise ValueError("save_run needs at least one policy")
    if len(rows) != n:
        raise ValueError(f"{len(rows)} metadata rows for {n} policies")
    states = np.asarray(visited_states, dtype=np.float32)
    if states.ndim != 3 or states.shape[0] != n or states.shape[2] != STATE_DIM:
        raise ValueError(f"visited_states must be [{n}, S, {STATE_DIM}], got {states.shape}")
    if not np.all(np.isfinite(states)):
        raise ValueError("visited_states contain non-finite values")

    weights_rel = f"weights/{run_id}.safetensors"
    out_rows = []
    for i, row in enumerate(rows):
        lacking = [k for k in _REQUIRED_ROW_KEYS if k not in row]
        if lacking:
            raise ValueError(f"metadata row {i} lacks {lacking}")
        r = dict(row)
        r.setdefault("policy_id", f"{run_id}/{i}")
        for k in _OPTIONAL_FLOAT_KEYS:
            r.setdefault(k, math.nan)
        r.update(run_id=run_id, weights_file=weights_rel, index_in_file=i)
        out_rows.append(r)
    ids = [str(r["policy_id"]) for r in out_rows]
    if len(set(ids)) != n:
        raise ValueError(f"duplicate policy_id within run {run_id!r}")
    bank = PolicyBank.from_policies(list(policies), ids)
    new = pd.DataFrame(out_rows)
    new = new[list(MANIFEST_COLUMNS) + [c for c in new.columns if c not in MANIFEST_COLUMNS]]

    directory.mkdir(parents=True, exist_ok=True)
    with _locked(directory):
        manifest_path = directory / "manifest.csv"
        if manifest_path.exists():
            old = _read_manifest(manifest_path)
            old = old[old["run_id"] != run_id]
            clash = sorted(set(old["policy_id"]) & set(ids))
            if clash:
                raise LibraryError(f"policy ids {clash[:5]} of run {run_id!r} already in {manifest_path}")
            manifest = pd.concat([old, new], ignore_index=True)
        else:
            manifest = new
        info_path = directory / "library.json"
        info = _read_json(info_path) if info_path.exists() else _new_info()

        meta = {
            "format": _WEIGHTS_FORMAT,
            "format_version": str(LIBRARY_FORMAT_VERSION),
            "run_id": run_id,
            "policy_ids": json.dumps(ids),
        }
        tensors = bank.to_state_dict()
        _atomic_write(directory / weights_rel, lambda tmp: save_file(tensors, tmp, metadata=meta))
        smeta = {"format": _STATES_FORMAT, "run_id": run_id, "policy_ids": json.dumps(ids)}
        st = {"states": torch.from_numpy(np.ascontiguousarray(states))}
        _atomic_write(directory / f"states/{run_id}.safetensors", lambda tmp: save_file(st, tmp, metadata=smeta))
        _atomic_write(manifest_path, lambda tmp: manifest.to_csv(tmp, index=False))

        info.setdefault("runs", {})[run_id] = {
            "command": command,
            "git_commit": git_commit if git_commit is not None else current_commit(),
            "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "n_policies": n,
            "n_visited_states": int(states.shape[1]),
            "config": config,
        }

        def _write_info(tmp: str) -> None:
            with open(tmp, "w", encoding="utf-8") as fh:
                json.dump(info, fh, indent=2, sort_keys=False, default=str)

        _atomic_write(info_path, _write_info)
    return ids


# -- reading -------------------------------------------------------------------------------------------------
def _load_tensors(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    if not path.is_file():
        raise LibraryError(f"policy library file missing: {path}")
    try:
        tensors = load_file(path)
        with safe_open(path, framework="pt") as fh:
            meta = fh.metadata() or {}
    except Exception as exc:  # safetensors raises its own error types for truncated/corrupt headers
        raise LibraryError(f"cannot read policy library file {path}: {exc}") from exc
    return tensors, meta


class PolicyLibrary:
    """A loaded policy library (read-only; safe to cache and share).

    Attributes
    ----------
    directory : Path
    manifest : DataFrame
        One row per policy, row ``i`` is policy ``i`` of :attr:`bank`.
    bank : PolicyBank
        All policies, in manifest order; ``bank.ids == manifest.policy_id``.
    info : dict
        Contents of ``library.json``.
    """

    def __init__(self, directory: Path, manifest: pd.DataFrame, bank: PolicyBank, info: dict[str, Any]):
        self.directory = directory
        #: the library's name in selection records: its folder's name, or the sets' names joined by "+"
        self.name = Path(directory).name
        #: the named sets (:mod:`bsel.policies.sets`) this library is made of; empty for a folder loaded by path
        self.sets: tuple[str, ...] = ()
        #: ``(name, folder)`` of each part: what :func:`bsel.policies.sets.load_library_folders` loads again
        self.folders: tuple[tuple[str, str], ...] = ((self.name, str(directory)),)
        self.manifest = manifest
        self.bank = bank
        self.info = info
        self._states: dict[str, np.ndarray] = {}
        #: run id -> (library folder, run id there), for runs whose states are not under ``directory``
        self._run_homes: dict[str, tuple[Path, str]] = {}

    def named(self, name: str, sets: tuple[str, ...] = ()) -> PolicyLibrary:
        """This library under another name (and the sets it is), as a shallow copy: the loaded weights and
        manifest are shared, the original (a cached object, in the app) is left as it is."""
        view = copy.copy(self)
        view.name, view.sets, view.folders = name, tuple(sets), ((name, str(self.directory)),)
        return view

    @classmethod
    def combine(cls, libraries: Mapping[str, PolicyLibrary]) -> PolicyLibrary:
        """One library of several named sets (``--library-set heating,site``), in the order given.

        Each policy id and run id is prefixed with its set's name (``site:base_w0_s0/0``) so that the sets' ids
        stay distinct; the manifest gains the column ``library_set``. Visited states are read from each set's own
        folder. A single set is returned as it is (ids unprefixed).
        """
        if not libraries:
            raise ValueError("combine() needs at least one library set")
        if len(libraries) == 1:
            return next(iter(libraries.values()))
        parts, tensors, homes, ids, flags = [], {k: [] for k in STACKED_KEYS}, {}, [], []
        for name, library in libraries.items():
            m = library.manifest.copy()
            m["library_set"] = name
            m["policy_id"] = name + ":" + m["policy_id"].astype(str)
            for run_id in m["run_id"].astype(str).unique():
                homes[f"{name}:{run_id}"] = library._run_homes.get(run_id, (library.directory, run_id))
            m["run_id"] = name + ":" + m["run_id"].astype(str)
            parts.append(m)
            ids.extend(m["policy_id"])
            for k in STACKED_KEYS:
                tensors[k].append(library.bank.tensors[k])
            flags.append(library.bank.clipped)
        bank = PolicyBank({k: torch.cat(v) for k, v in tensors.items()}, ids, torch.cat(flags))
        info = {
            "format": "bsel-policy-library",
            "format_version": LIBRARY_FORMAT_VERSION,
            "sets": {name: library.info for name, library in libraries.items()},
        }
        first = next(iter(libraries.values()))
        combined = cls(first.directory, pd.concat(parts, ignore_index=True), bank, info)
        combined._run_homes = homes
        combined.name = "+".join(libraries)
        combined.sets = tuple(s for library in libraries.values() for s in library.sets)
        combined.folders = tuple((name, str(library.directory)) for name, library in libraries.items())
        return combined

    @classmethod
    def load(cls, library_dir: str | os.PathLike = DEFAULT_LIBRARY_DIR) -> PolicyLibrary:
        """Load ``library.json``, ``manifest.csv`` and every weights file they reference.

        Raises
        ------
        LibraryError
            A file is missing or unreadable, the format version is unknown, or a manifest row points to a
            tensor that is not there. The message names the file.
        """
        directory = Path(library_dir)
        if not directory.is_dir():
            raise LibraryError(f"policy library directory missing: {directory}")
        info_path = directory / "library.json"
        info = _read_json(info_path)
        if info.get("format_version") != LIBRARY_FORMAT_VERSION:
            raise LibraryError(
                f"{info_path}: format_version {info.get('format_version')!r}, this bsel reads {LIBRARY_FORMAT_VERSION}"
            )
        manifest_path = directory / "manifest.csv"
        manifest = _read_manifest(manifest_path)
        if manifest["policy_id"].duplicated().any():
            dup = manifest.loc[manifest["policy_id"].duplicated(), "policy_id"].tolist()[:5]
            raise LibraryError(f"{manifest_path}: duplicate policy_id {dup}")
        if manifest.empty:
            raise LibraryError(f"{manifest_path} lists no policies")
        try:
            index_in_file = manifest["index_in_file"].astype(np.int64).to_numpy()
        except (ValueError, TypeError) as exc:
            raise LibraryError(f"{manifest_path}: bad index_in_file: {exc}") from exc

        files: list[dict[str, torch.Tensor]] = []
        offsets: dict[str, int] = {}
        global_idx = np.empty(len(manifest), dtype=np.int64)
        total = 0
        for wf, pos in manifest.groupby("weights_file", sort=False).indices.items():
            path = directory / wf
            tensors, meta = _load_tensors(path)
            absent = [k for k in STACKED_KEYS if k not in tensors]
            if absent:
                raise LibraryError(f"policy library file {path} lacks tensors {absent}")
            n_file = int(tensors["log_std"].shape[0])
            if CLIPPED_KEY not in tensors:  # a file of sigmoid policies only
                tensors[CLIPPED_KEY] = torch.zeros(n_file)
            elif tuple(tensors[CLIPPED_KEY].shape) != (n_file,):
                raise LibraryError(
                    f"policy library file {path}: {CLIPPED_KEY!r} has shape "
                    f"{tuple(tensors[CLIPPED_KEY].shape)}, expected ({n_file},)"
                )
            file_ids = json.loads(meta["policy_ids"]) if "policy_ids" in meta else None
            for row in pos:
                k = int(index_in_file[row])
                pid = manifest["policy_id"].iat[row]
                if not 0 <= k < n_file:
                    raise LibraryError(
                        f"{manifest_path}: policy {pid!r} points to index {k} of {path}, which holds {n_file}"
                    )
                if file_ids is not None and file_ids[k] != pid:
                    raise LibraryError(
                        f"{manifest_path}: policy {pid!r} points to index {k} of {path}, which is {file_ids[k]!r}"
                    )
                global_idx[row] = total + k
            offsets[wf] = total
            total += n_file
            files.append(tensors)
        sel = torch.as_tensor(global_idx)
        stacked = {
            k: (files[0][k] if len(files) == 1 else torch.cat([f[k] for f in files])).index_select(0, sel)
            for k in (*STACKED_KEYS, CLIPPED_KEY)
        }
        try:
            bank = PolicyBank(stacked, manifest["policy_id"].tolist())
        except (KeyError, ValueError) as exc:
            raise LibraryError(f"inconsistent tensors in {directory / 'weights'}: {exc}") from exc
        return cls(directory, manifest.reset_index(drop=True), bank, info)

    # -- basic -----------------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.manifest)

    def __repr__(self) -> str:
        return f"PolicyLibrary({str(self.directory)!r}, n_policies={len(self)})"

    @property
    def ids(self) -> list[str]:
        """Policy ids in manifest order."""
        return self.bank.ids

    def policy(self, i: int) -> ZonePolicy:
        """Policy ``i`` as a :class:`ZonePolicy`."""
        return self.bank.policy(i)

    @property
    def objectives(self) -> tuple[str, ...]:
        """The objectives the library's policies were trained for (:mod:`bsel.objective`), in manifest order of
        first appearance. Policies trained before the manifest recorded it were trained for the thesis reward
        ``heating``."""
        if "objective" not in self.manifest:
            return ("heating",)
        return tuple(dict.fromkeys(self.manifest["objective"].fillna("heating").astype(str)))

    @functools.cached_property
    def digest(self) -> str:
        """Content digest of the whole library (16 hex digits of the SHA-256 of its policy ids and digests): what
        a selection records so that it is never exported or validated with other weights."""
        h = hashlib.sha256()
        for pid, d in zip(self.ids, self.policy_digests, strict=True):
            h.update(f"{pid}={d};".encode())
        return h.hexdigest()[:16]

    @functools.cached_property
    def policy_digests(self) -> tuple[str, ...]:
        """Content digest of each policy, in manifest order (one per :attr:`ids` entry).

        The first 16 hex digits of the SHA-256 of the policy's tensors in the bank: for every key of
        :data:`~bsel.policies.bank.STACKED_KEYS` in that order, the key, the shape of the policy's slice and its
        little-endian float32 bytes. Ids name a training run, digests its weights: a retrained library keeps its
        ids and changes its digests, so what is stored per digest (ground truth in the results store) is never
        taken for another version's weights. The same weights give the same digest in any library, subset or
        reload. A policy with the ``clip`` action map also hashes the key :data:`~bsel.policies.bank.CLIPPED_KEY`
        (a ``sigmoid`` policy's digest is as it was before that map existed). Computed once per object (tens of
        milliseconds for 480 policies); the tuple is never mutated.
        """
        n = len(self.bank)
        arrays = []
        for key in STACKED_KEYS:
            t = self.bank.tensors[key].detach().to(torch.float32).contiguous().cpu().numpy()
            arrays.append((key, np.ascontiguousarray(t, dtype="<f4").reshape(n, -1), tuple(t.shape[1:])))
        digests = []
        for i in range(n):
            h = hashlib.sha256()
            for key, flat, shape in arrays:
                h.update(f"{key}{list(shape)}".encode())
                h.update(flat[i].tobytes())
            if bool(self.bank.clipped[i]):
                h.update(CLIPPED_KEY.encode())
            digests.append(h.hexdigest()[:16])
        return tuple(digests)

    # -- visited states --------------------------------------------------------------------------------------
    def _states_path(self, run_id: str) -> Path:
        folder, own_id = self._run_homes.get(run_id, (self.directory, run_id))
        return folder / "states" / f"{own_id}.safetensors"

    def _run_states(self, run_id: str) -> np.ndarray:
        if run_id not in self._states:
            path = self._states_path(run_id)
            tensors, _ = _load_tensors(path)
            if "states" not in tensors:
                raise LibraryError(f"policy library file {path} lacks tensor 'states'")
            arr = tensors["states"].numpy()
            if arr.ndim != 3 or arr.shape[2] != STATE_DIM:
                raise LibraryError(f"policy library file {path}: states have shape {arr.shape}")
            self._states[run_id] = arr
        return self._states[run_id]

    def _states_of(self, i: int) -> np.ndarray:
        run_id = self.manifest["run_id"].iat[i]
        arr = self._run_states(run_id)
        k = int(self.manifest["index_in_file"].iat[i])
        if k >= arr.shape[0]:
            raise LibraryError(
                f"{self._states_path(run_id)} has {arr.shape[0]} rows, policy {self.ids[i]!r} needs row {k}"
            )
        return arr[k]

    def visited_states(self, policy_idx: int | Sequence[int] | None = None) -> np.ndarray:
        """Visited-state samples: ``[S, 6]`` for one index, ``[k, S, 6]`` for a sequence, ``[P, S, 6]`` all.

        Raises ``ValueError`` if several policies are asked for and their runs stored different sizes S.
        """
        if policy_idx is not None and np.ndim(policy_idx) == 0:
            return self._states_of(int(policy_idx))
        idx = range(len(self)) if policy_idx is None else [int(i) for i in policy_idx]
        parts = [self._states_of(i) for i in idx]
        sizes = {p.shape[0] for p in parts}
        if len(sizes) > 1:
            raise ValueError(f"policies store different numbers of visited states {sorted(sizes)}; ask one by one")
        return np.stack(parts) if parts else np.zeros((0, 0, STATE_DIM), np.float32)

    def pooled_states(self, n: int, seed: int = 0) -> np.ndarray:
        """A fixed, seeded sample ``[n, 6]`` of the visited states pooled over all policies (METHOD.md 5.1).

        Sampled without replacement (with replacement only if the pool is smaller than ``n``); the same
        library and seed give the same sample.
        """
        if n < 0:
            raise ValueError("n must be >= 0")
        pool = np.concatenate([self._states_of(i) for i in range(len(self))])
        rng = np.random.default_rng(seed)
        pick = rng.choice(len(pool), size=n, replace=n > len(pool))
        return pool[pick].astype(np.float32)

    # -- selection of rows -----------------------------------------------------------------------------------
    def filter(self, **conditions: Any) -> np.ndarray:
        """Indices (manifest order) of the policies matching every condition.

        A condition is ``column=value`` (equality; NaN matches NaN), ``column=[v1, v2]`` (membership; also
        tuple, set, array) or ``column=callable`` (``callable(series) -> bool mask``). Example:
        ``lib.filter(zone="Core_ZN", diversity_weight=[0.0, 0.1])``.
        """
        mask = np.ones(len(self.manifest), dtype=bool)
        for col, cond in conditions.items():
            if col not in self.manifest.columns:
                raise KeyError(f"manifest has no column {col!r}; columns: {list(self.manifest.columns)}")
            series = self.manifest[col]
            if callable(cond):
                m = np.asarray(cond(series), dtype=bool)
            elif isinstance(cond, list | tuple | set | frozenset | np.ndarray | pd.Series):
                m = series.isin(list(cond)).to_numpy()
            elif isinstance(cond, float) and math.isnan(cond):
                m = series.isna().to_numpy()
            else:
                m = (series == cond).to_numpy()
            mask &= m
        return np.flatnonzero(mask)

    def summary(self) -> dict[str, Any]:
        """Counts for display: policies, runs, and the distinct zones, variants, weights and seeds."""
        m = self.manifest
        return {
            "directory": str(self.directory),
            "format_version": self.info.get("format_version"),
            "n_policies": len(m),
            "n_runs": int(m["run_id"].nunique()),
            "zones": sorted(m["zone"].dropna().unique().tolist()),
            "variants": sorted(m["variant"].dropna().unique().tolist()),
            "diversity_weights": sorted(float(w) for w in m["diversity_weight"].dropna().unique()),
            "seeds": sorted(int(s) for s in m["seed"].dropna().unique()),
            "policies_per_zone": {str(k): int(v) for k, v in m["zone"].value_counts().sort_index().items()},
            "evaluated_on_source": int(m["source_hvac_kwh"].notna().sum()),
        }
