"""Load and check an exported package (``bsel export``'s zip) for the runtime, with onnxruntime only.

:func:`load_package` opens the zip, checks the manifest (format, input and output of the models, state order,
action range) and each zone's model (its sha256 against the manifest, its input ``obs [N, 6]`` and output
``action [N, 1]``), and returns a :class:`DeployPackage` that runs the zones' policies on raw observations.
Nothing here imports torch: a BMS integration needs numpy and onnxruntime only.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bsel.errors import InputError
from bsel.runtime.points import STATE_NAMES

__all__ = ["EXPORT_FORMAT", "DeployPackage", "PolicyFailure", "ZonePackage", "load_package"]

#: The manifest format the runtime reads (``bsel.selection.export.EXPORT_FORMAT``).
EXPORT_FORMAT = "bsel-export/1"
_STATE_DIM = len(STATE_NAMES)


class PolicyFailure(RuntimeError):
    """A zone's model failed or returned something that is not one finite fraction (the zone is handed back)."""


@dataclass(frozen=True)
class ZonePackage:
    """One zone of a package.

    Attributes
    ----------
    zone : the zone's name (EnergyPlus spelling, as in the manifest).
    policy_id : the policy it runs (``"fixed:F"`` for a constant fraction).
    file : the model's path in the zip.
    floor : the zone's ventilation floor (fraction) from the manifest; ``None``: a scheduled minimum, so the
        runtime needs the building's own minimum of the step (point ``<zone>/building_min_fraction``).
    fixed_fraction : the constant of a ``"fixed:F"`` zone, else ``None``.
    """

    zone: str
    policy_id: str
    file: str
    floor: float | None
    fixed_fraction: float | None


@dataclass
class DeployPackage:
    """An exported package, checked and ready to run.

    Attributes
    ----------
    path : the zip.
    manifest : its ``manifest.json``.
    zones : the zones to control, in manifest order.
    action_low, action_high : the validated action range (fraction of the maximum flow).
    """

    path: Path
    manifest: dict[str, Any]
    zones: dict[str, ZonePackage]
    action_low: float
    action_high: float
    _sessions: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def building(self) -> str | None:
        """The building the selection was made for (manifest ``building``)."""
        return self.manifest.get("building")

    @property
    def validated(self) -> bool:
        """Whether the export came with a validation report (manifest ``validation.validated``)."""
        return bool((self.manifest.get("validation") or {}).get("validated"))

    def action(self, zone: str, obs: np.ndarray) -> float:
        """The zone's policy action (fraction) for one raw observation ``obs [6]`` (state order of the manifest).

        Raises
        ------
        PolicyFailure
            onnxruntime raised, or the output is not one finite number.
        """
        x = np.asarray(obs, dtype=np.float32).reshape(1, _STATE_DIM)
        try:
            out = self._sessions[zone].run(["action"], {"obs": x})[0]
        except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own types; the zone is handed back
            raise PolicyFailure(f"zone {zone!r}: the model failed: {exc}") from exc
        out = np.asarray(out, dtype=np.float64).reshape(-1)
        if out.shape != (1,) or not math.isfinite(float(out[0])):
            raise PolicyFailure(f"zone {zone!r}: the model returned {out!r}, expected one finite fraction")
        return float(out[0])


def _fail(path: Path, what: str) -> InputError:
    return InputError(f"{path}: {what}")


def _number(path: Path, where: str, value: Any, *, allow_none: bool = False) -> float | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(float(value)):
        raise _fail(path, f"manifest.json, field {where}: expected a finite number, got {value!r}")
    return float(value)


def load_package(path: str | os.PathLike[str], zones: Iterable[str] | None = None) -> DeployPackage:
    """Open and check an exported package; keep only ``zones`` (default: every zone of the manifest).

    Zone names are matched without case (as in EnergyPlus) and kept in the manifest's spelling.

    Raises
    ------
    InputError
        The file is not a readable zip, the manifest is not a ``bsel-export/1`` manifest of ``obs [N, 6]`` ->
        ``action [N, 1]`` models in the runtime's state order, a model is missing, does not match its sha256 or
        does not load, or a requested zone is not in the package; the message names the file and field.
    """
    import onnxruntime as ort

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: the package file does not exist")
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise _fail(path, f"not a readable zip file ({exc}); expected the zip written by bsel export") from exc
    with zf:
        try:
            manifest = json.loads(zf.read("manifest.json"))
        except KeyError:
            raise _fail(path, "the zip has no manifest.json; expected the zip written by bsel export") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise _fail(path, f"manifest.json is not valid JSON ({exc})") from exc
        if not isinstance(manifest, Mapping):
            raise _fail(path, "manifest.json: expected a JSON object")
        if manifest.get("format") != EXPORT_FORMAT:
            got = manifest.get("format")
            raise _fail(path, f"manifest.json, field format: expected {EXPORT_FORMAT!r}, got {got!r}")
        expect = {
            "input": {"name": "obs", "dtype": "float32", "shape": ["N", _STATE_DIM]},
            "output": {"name": "action", "dtype": "float32", "shape": ["N", 1]},
        }
        for key, want in expect.items():
            if manifest.get(key) != want:
                raise _fail(path, f"manifest.json, field {key}: expected {want}, got {manifest.get(key)!r}")
        if list(manifest.get("state_names") or []) != list(STATE_NAMES):
            raise _fail(
                path,
                f"manifest.json, field state_names: expected {list(STATE_NAMES)}, got {manifest.get('state_names')!r}",
            )
        action = manifest.get("action") or {}
        low = _number(path, "action.low", action.get("low"))
        high = _number(path, "action.high", action.get("high"))
        if not 0.0 <= low < high <= 1.0:
            raise _fail(path, f"manifest.json, field action: expected 0 <= low < high <= 1, got {low:g}, {high:g}")
        entries = manifest.get("zones")
        if not isinstance(entries, Mapping) or not entries:
            raise _fail(path, "manifest.json, field zones: expected a non-empty object of zones")
        by_lower = {str(z).lower(): str(z) for z in entries}
        if zones is None:
            wanted = list(entries)
        else:
            wanted = []
            for z in zones:
                name = by_lower.get(str(z).lower())
                if name is None:
                    raise _fail(path, f"zone {z!r} is not in the package; it has {', '.join(sorted(entries))}")
                if name not in wanted:
                    wanted.append(name)
            if not wanted:
                raise _fail(path, "no zone asked for")
        out: dict[str, ZonePackage] = {}
        sessions: dict[str, Any] = {}
        for zone in wanted:
            entry = entries[zone]
            where = f"zones.{zone}"
            if not isinstance(entry, Mapping) or not isinstance(entry.get("file"), str):
                raise _fail(path, f"manifest.json, field {where}.file: expected the model's path in the zip")
            try:
                model = zf.read(entry["file"])
            except KeyError:
                raise _fail(path, f"manifest.json, field {where}.file: {entry['file']!r} is not in the zip") from None
            digest = hashlib.sha256(model).hexdigest()
            if digest != entry.get("sha256"):
                raise _fail(
                    path, f"{entry['file']}: sha256 {digest} differs from the manifest's {entry.get('sha256')!r}"
                )
            floor = _number(path, f"{where}.floor", entry.get("floor"), allow_none=True)
            fixed = _number(path, f"{where}.fixed_fraction", entry.get("fixed_fraction"), allow_none=True)
            if floor is not None and not 0.0 <= floor <= high:
                raise _fail(path, f"manifest.json, field {where}.floor: {floor:g} is outside [0, {high:g}]")
            try:
                session = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
            except Exception as exc:  # noqa: BLE001 - onnxruntime's own error types
                raise _fail(path, f"{entry['file']}: onnxruntime cannot load the model ({exc})") from exc
            ins, outs = session.get_inputs(), session.get_outputs()
            if (
                [i.name for i in ins] != ["obs"]
                or [o.name for o in outs] != ["action"]
                or ins[0].shape[1:] != [_STATE_DIM]
            ):
                raise _fail(path, f"{entry['file']}: expected one input obs [N, {_STATE_DIM}] and one output action")
            sessions[zone] = session
            out[zone] = ZonePackage(zone, str(entry.get("policy_id")), entry["file"], floor, fixed)
    return DeployPackage(path, dict(manifest), out, low, high, sessions)
