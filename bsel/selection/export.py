"""Export a selection for deployment: per zone the chosen policy as ONNX, with a manifest and a README, in a zip.

Each ONNX model maps raw observations ``obs`` (float32 ``[N, 6]``, state order and units of
:data:`bsel.spaces.STATE_NAMES` / :data:`bsel.spaces.STATE_UNITS`) to the deterministic action ``action``
(float32 ``[N, 1]``, VAV minimum air-flow fraction in [0.1, 1]). The policy's frozen observation normalisation
``clip((obs - mean) / sqrt(var + 1e-8), -10, 10)`` and the policy's action map (the squashing
``0.1 + 0.9 * sigmoid(x)``, or for a policy with the ``clip`` map ``0.1 + 0.9 * (clip(x, -1, 1) + 1) / 2``; the
manifest names each zone's) are part of the graph, so a BMS integration needs nothing but onnxruntime.

Zip layout::

    manifest.json          zone -> policy id, file, sha256, normalisation mean/var, scores; state order and
                           units, action range, the method pair and every selection option
    README.txt             how to run a policy with onnxruntime
    selection.json         the selection the export was made from (bsel-selection/1)
    policies/<zone>.onnx   one model per zone

The models are written with the TorchScript-based exporter of ``torch.onnx.export`` (``dynamo=False``), which
needs no ``onnxscript``; opset :data:`ONNX_OPSET`. Every model is run with onnxruntime right after export and
compared with the torch policy (:data:`EXPORT_TOLERANCE`).
"""

from __future__ import annotations

import copy
import datetime as dt
import hashlib
import io
import json
import os
import re
import tempfile
import warnings
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from bsel.policies.library import PolicyLibrary
from bsel.policies.network import OBS_CLIP, OBS_EPS, ZonePolicy
from bsel.selection.assignment import fixed_fraction
from bsel.selection.records import Selection, jsonable
from bsel.spaces import ACTION_HIGH, ACTION_LOW, ACTION_SPAN, STATE_DIM, STATE_NAMES, STATE_UNITS, action_map_name

__all__ = [
    "EXPORT_FORMAT",
    "EXPORT_TOLERANCE",
    "ONNX_OPSET",
    "DeployedPolicy",
    "export_plan",
    "export_selection",
    "policy_to_onnx",
]

#: ``format`` of the export manifest.
EXPORT_FORMAT = "bsel-export/1"
#: ONNX opset of the exported models (onnxruntime >= 1.12 runs it).
ONNX_OPSET = 17
#: Largest accepted difference between onnxruntime's and torch's action on the export check states.
EXPORT_TOLERANCE = 1e-5
#: Number of states each exported model is checked on (around and beyond the policy's normalisation range).
_CHECK_STATES = 256

_README = """\
bsel policy export ({fmt})
{rule}

Building: {building}
Selected: {created} with {code} (methods {step3} then {step5}, reward "{reward}")
Exported: {exported} with {exporter}

One ONNX model per VAV zone, in policies/. manifest.json maps each zone to its file and lists the policy id,
its normalisation statistics, its scores and the selection options.

Input  "obs":    float32, shape [N, 6], raw units, in this order:
{states}
Output "action": float32, shape [N, 1], the zone's VAV box minimum air-flow fraction in [{low}, {high}]
                 (the deterministic action of the policy; normalisation and action map are inside the model).

Run it (Python, needs only numpy and onnxruntime):

    import json, zipfile
    import numpy as np
    import onnxruntime as ort

    with zipfile.ZipFile("{zipname}") as zf:
        manifest = json.loads(zf.read("manifest.json"))
        zone = "{zone}"
        entry = manifest["zones"][zone]
        session = ort.InferenceSession(zf.read(entry["file"]), providers=["CPUExecutionProvider"])

    # one row per time step: outdoor C, direct solar W/m2, hour 0-23, zone RH %, zone temperature C, occupied 0/1
    obs = np.array([[-5.0, 300.0, 10, 30.0, 21.5, 1]], dtype=np.float32)
    action = session.run(["action"], {{"obs": obs}})[0][:, 0]
    print(zone, entry["policy_id"], action)

Feed the state at the start of each 15-minute step and write the action to the zone's VAV minimum air-flow
fraction setpoint. Other runtimes (C, C++, C#, Java, JavaScript) load the same .onnx files.
"""


class DeployedPolicy(nn.Module):
    """A policy's deterministic action as one module: raw ``obs [N, 6]`` -> ``action [N, 1]`` in [0.1, 1].

    ``action = 0.1 + 0.9 * sigmoid(actor(clip((obs - mean) / sqrt(var + 1e-8), -10, 10)))``, the policy's
    frozen normalisation statistics as constants; for a policy with the ``clip`` action map
    ``0.1 + 0.9 * (clip(actor(...), -1, 1) + 1) / 2`` instead.
    """

    def __init__(self, policy: ZonePolicy, floor: float | None = None):
        super().__init__()
        self.clipped = bool(policy.clipped)
        self.floor = float(floor) if floor is not None else None
        self.actor = copy.deepcopy(policy.actor).float().eval()
        self.register_buffer("obs_mean", policy.obs_mean.detach().clone().float().reshape(1, STATE_DIM))
        self.register_buffer("obs_var", policy.obs_var.detach().clone().float().reshape(1, STATE_DIM))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = torch.clamp((obs - self.obs_mean) / torch.sqrt(self.obs_var + OBS_EPS), -OBS_CLIP, OBS_CLIP)
        if self.clipped:
            action = ACTION_LOW + ACTION_SPAN * 0.5 * (torch.clamp(self.actor(x), -1.0, 1.0) + 1.0)
        else:
            action = ACTION_LOW + ACTION_SPAN * torch.sigmoid(self.actor(x))
        return action if self.floor is None else torch.clamp(action, min=self.floor)


class ConstantFraction(nn.Module):
    """A zone held at one minimum fraction (a ``"fixed:F"`` zone of a refined assignment): ``action [N, 1]`` is
    ``F`` for every row of ``obs [N, 6]``."""

    def __init__(self, fraction: float):
        super().__init__()
        self.fraction = float(fraction)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs[:, :1] * 0.0 + self.fraction


def policy_to_onnx(
    policy: ZonePolicy | float, *, metadata: Mapping[str, str] | None = None, floor: float | None = None
) -> bytes:
    """The ONNX model (bytes) of a policy's deterministic action; input ``obs [N, 6]``, output ``action [N, 1]``.

    ``policy`` may be a constant fraction (a float). ``floor``: the zone's ventilation floor, applied inside the
    model (``max(action, floor)``). ``metadata`` is stored in the model's ``metadata_props``.
    """
    import onnx

    if isinstance(policy, float | int):
        module = ConstantFraction(max(float(policy), float(floor or 0.0))).eval()
    else:
        module = DeployedPolicy(policy, floor).eval()
    dummy = torch.zeros(2, STATE_DIM, dtype=torch.float32)
    buf = io.BytesIO()
    kwargs: dict[str, Any] = dict(
        input_names=["obs"],
        output_names=["action"],
        dynamic_axes={"obs": {0: "N"}, "action": {0: "N"}},
        opset_version=ONNX_OPSET,
        do_constant_folding=True,
    )
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter is deprecated in torch >= 2.9, not removed
        torch.onnx.export(module, (dummy,), buf, dynamo=False, **kwargs)
    model = onnx.load_from_string(buf.getvalue())
    model.doc_string = "bsel zone policy: obs [N,6] raw units -> VAV minimum air-flow fraction [N,1] in [0.1, 1]"
    for key, value in (metadata or {}).items():
        prop = model.metadata_props.add()
        prop.key, prop.value = str(key), str(value)
    onnx.checker.check_model(model)
    return model.SerializeToString()


def _check_states(policy: ZonePolicy, n: int = _CHECK_STATES) -> np.ndarray:
    """States around the policy's normalisation range (+-4 std, so some are clipped), float32 ``[n, 6]``."""
    rng = np.random.default_rng(0)
    mean = policy.obs_mean.detach().numpy().astype(np.float64)
    std = np.sqrt(policy.obs_var.detach().numpy().astype(np.float64) + OBS_EPS)
    return (mean + std * rng.uniform(-4.0, 4.0, size=(n, STATE_DIM))).astype(np.float32)


def _max_onnx_error(model: bytes, policy: ZonePolicy | float, floor: float | None = None, states=None) -> float:
    """Largest difference between onnxruntime's action and the policy's own (or the constant), floored."""
    import onnxruntime as ort

    obs = _check_states(policy) if states is None else states
    session = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
    got = session.run(["action"], {"obs": obs})[0].reshape(-1)
    if isinstance(policy, float | int):
        want = np.full(len(obs), float(policy))
    else:
        want = policy.act(obs, deterministic=True).reshape(-1).astype(np.float64)
    if floor is not None:
        want = np.maximum(want, float(floor))
    return float(np.max(np.abs(got.astype(np.float64) - want)))


def _load_selection(selection: Selection | Mapping[str, Any] | str | os.PathLike[str]) -> Selection:
    if isinstance(selection, Selection):
        return selection
    if isinstance(selection, Mapping):
        return Selection.from_dict(selection)
    return Selection.from_json(selection)


def _file_names(zones: Iterable[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    used: set[str] = set()
    for zone in zones:
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", zone).strip("._") or "zone"
        name, n = stem, 1
        while name.lower() in used:
            n += 1
            name = f"{stem}-{n}"
        used.add(name.lower())
        out[zone] = f"policies/{name}.onnx"
    return out


def _resolve_index(library: PolicyLibrary, zone: str, policy_id: str, policy_index: int) -> int:
    ids = library.ids
    if 0 <= policy_index < len(ids) and ids[policy_index] == policy_id:
        return policy_index
    try:
        return ids.index(policy_id)
    except ValueError:
        raise ValueError(
            f"zone {zone!r}: selected policy {policy_id!r} is not in the library {library.directory}"
        ) from None


def _validated_assignment(sel: Selection, validation, allow_unvalidated: bool) -> dict[str, Any]:
    """What a validation report allows to be exported: ``{"assignment": {zone: policy_id | None} | None,
    "manifest": {...}}`` (``assignment`` ``None``: export the selection as it is)."""
    if validation is None:
        if not allow_unvalidated:
            raise ValueError(
                "this selection has not been validated: validate it first (bsel validate --guard --out "
                "validation.json, then export with --validation validation.json), or confirm an unvalidated "
                "export explicitly (--unvalidated)"
            )
        return {"assignment": None, "manifest": {"validated": False}}
    if validation.get("format") != "bsel-validation/1":
        raise ValueError(f"validation: expected a bsel-validation/1 report, got format {validation.get('format')!r}")
    if sel.building and validation.get("building") and sel.building != validation["building"]:
        raise ValueError(
            f"the validation is of building {validation['building']!r}, the selection was made for {sel.building!r}"
        )
    validated = validation.get("assignment") or {}
    wrong = [z for z, p in validated.items() if p is not None and z in sel.zones and sel.zones[z].policy_id != p]
    if wrong:
        raise ValueError(f"the validation ran other policies than this selection in zones {', '.join(sorted(wrong))}")
    guarded = validation.get("guarded")
    if guarded is not None:
        assignment, verdict, choice = dict(guarded["assignment"]), dict(guarded["verdict"]), guarded.get("choice")
    else:
        assignment, verdict, choice = dict(validated), dict(validation.get("verdict") or {}), "selected"
        if not verdict.get("improvement"):
            raise ValueError(
                "the validation shows this selection is not better than the building's own controller "
                f"({verdict.get('reason', 'no improvement')}); validate with the guard to keep only the zones "
                "whose policy helps"
            )
    manifest = {
        "validated": True,
        "guarded": guarded is not None,
        "choice": choice,
        "start": validation.get("start"),
        "days": validation.get("days"),
        "rotate": bool(validation.get("rotate", False)),
        "objective": validation.get("objective"),
        "group_id": validation.get("group_id"),
        "verdict": verdict.get("summary"),
        "energy_change": verdict.get("energy_change"),
        "discomfort_change": verdict.get("discomfort_change"),
        "default_controller_zones": sorted(z for z in sel.zones if assignment.get(z) is None),
        "reverted": dict(guarded.get("reverted", {})) if guarded else {},
    }
    return {"assignment": assignment, "manifest": manifest}


def export_plan(
    selection: Selection | Mapping[str, Any] | str | os.PathLike[str],
    *,
    validation: Mapping[str, Any] | None = None,
    allow_unvalidated: bool = False,
    zones: Iterable[str] | None = None,
) -> list[dict[str, Any]]:
    """What the zip of :func:`export_selection` (same arguments) holds, zone by zone, without building it.

    Returns one dict per zone asked for, in order: ``zone``; ``policy_id``, the exported id (a library policy,
    ``"fixed:F"`` for a constant fraction) or ``None`` for a zone the guard handed back to the building's own
    controller (not in the zip); ``fixed_fraction`` (``None`` unless a constant); ``floor``, the zone's ventilation
    floor applied inside its model (``None``: a scheduled minimum, or no validation to take it from);
    ``selected_policy_id``; ``exported`` (``policy_id is not None``). Raises the ``ValueError`` of
    :func:`export_selection` for a report it refuses (another building, other policies, no improvement without the
    guard, no report without ``allow_unvalidated``)."""
    sel = _load_selection(selection)
    wanted = list(sel.zones) if zones is None else [str(z) for z in zones]
    missing = [z for z in wanted if z not in sel.zones]
    if missing:
        raise ValueError(f"zones {missing} are not in the selection (it has {sorted(sel.zones)})")
    checked = _validated_assignment(sel, validation, allow_unvalidated)
    floors = dict(validation.get("floors") or {}) if validation is not None else {}
    rows = []
    for zone in wanted:
        picked = sel.zones[zone].policy_id
        pid = picked if checked["assignment"] is None else checked["assignment"].get(zone)
        rows.append(
            {
                "zone": zone,
                "policy_id": pid,
                "fixed_fraction": None if pid is None else fixed_fraction(pid),
                "floor": floors.get(zone) if pid is not None else None,
                "selected_policy_id": picked,
                "exported": pid is not None,
            }
        )
    return rows


def export_selection(
    selection: Selection | Mapping[str, Any] | str | os.PathLike[str],
    library: PolicyLibrary,
    out_zip: str | os.PathLike[str],
    *,
    zones: Iterable[str] | None = None,
    created_utc: str | None = None,
    code_version: str | None = None,
    validation: Mapping[str, Any] | None = None,
    allow_unvalidated: bool = False,
) -> Path:
    """Write the selected policies of a selection as a deployable zip of ONNX models.

    Parameters
    ----------
    selection : a :class:`Selection`, its JSON dict, JSON text, or the path of a selection file.
    library : the library the selection was made from (policies are found by id; the manifest's index is used
        when it still points to the same id).
    out_zip : the zip to write (replaced atomically).
    zones : export only these zones (default: all zones of the selection).
    created_utc, code_version : recorded in the manifest (defaults: now, :func:`bsel.provenance.code_version`).
    validation : the ``bsel-validation/1`` report of this selection (``bsel validate --out``). With a guarded
        assignment, that is what is exported (zones the guard handed back are left to the building's own
        controller and listed in the manifest); without one, the selection is exported only when the verdict
        calls it an improvement.
    allow_unvalidated : export without a validation report (the manifest says so).

    Returns
    -------
    Path of the zip.

    Raises
    ------
    ValueError
        A selected policy is not in the library, a zone is not in the selection, or an exported model does not
        reproduce its policy within :data:`EXPORT_TOLERANCE`.
    """
    import onnxruntime as ort

    sel = _load_selection(selection)
    wanted = list(sel.zones) if zones is None else [str(z) for z in zones]
    missing = [z for z in wanted if z not in sel.zones]
    if missing:
        raise ValueError(f"zones {missing} are not in the selection (it has {sorted(sel.zones)})")
    if not wanted:
        raise ValueError("the selection has no zones to export")
    sel.check_library(library)
    checked = _validated_assignment(sel, validation, allow_unvalidated)
    plan = export_plan(sel, validation=validation, allow_unvalidated=allow_unvalidated, zones=wanted)
    if checked["assignment"] is not None:
        wanted = [row["zone"] for row in plan if row["exported"]]
        if not wanted:
            raise ValueError(
                "the guard handed every zone back to the building's own controller: no policy of this selection "
                "helps over the validated period, so there is nothing to export"
            )
    if created_utc is None:
        created_utc = dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    if code_version is None:
        from bsel.provenance import code_version as _code_version

        code_version = _code_version()

    files = _file_names(wanted)
    man = library.manifest
    models: dict[str, bytes] = {}
    zones_out: dict[str, Any] = {}
    cfg_step5 = sel.config.step5_method  # selections from before per-zone methods were recorded
    by_zone = {row["zone"]: row for row in plan}
    for zone in wanted:
        zs = sel.zones[zone]
        pid = by_zone[zone]["policy_id"]
        floor = by_zone[zone]["floor"]
        meta = {"bsel_format": EXPORT_FORMAT, "zone": zone, "policy_id": pid, "state_names": ",".join(STATE_NAMES)}
        constant = fixed_fraction(pid)
        if constant is not None:
            model = policy_to_onnx(constant, metadata=meta, floor=floor)
            err = _max_onnx_error(model, constant, floor, states=_check_states(library.policy(zs.policy_index)))
            if not err <= EXPORT_TOLERANCE:
                raise ValueError(f"zone {zone!r}: the ONNX model differs from {pid!r} by {err:.3g}")
            models[files[zone]] = model
            zones_out[zone] = {
                "policy_id": pid,
                "fixed_fraction": constant,
                "selected_policy_id": zs.policy_id,
                "refined": True,
                "floor": floor,
                "file": files[zone],
                "sha256": hashlib.sha256(model).hexdigest(),
                "check_max_abs_diff": err,
            }
            continue
        idx = _resolve_index(library, zone, pid, zs.policy_index if pid == zs.policy_id else -1)
        policy = library.policy(idx)
        model = policy_to_onnx(policy, metadata=meta, floor=floor)
        err = _max_onnx_error(model, policy, floor)
        if not err <= EXPORT_TOLERANCE:
            raise ValueError(f"zone {zone!r}: the ONNX model differs from policy {pid!r} by {err:.3g}")
        models[files[zone]] = model
        row = man.iloc[idx]
        best = zs.top_k[0].to_dict() if zs.top_k and pid == zs.policy_id else {}
        zones_out[zone] = {
            "policy_id": pid,
            "selected_policy_id": zs.policy_id,
            "refined": pid != zs.policy_id,
            "floor": floor,
            "policy_index": int(idx),
            "file": files[zone],
            "sha256": hashlib.sha256(model).hexdigest(),
            "score": best.get("score"),
            "ess": best.get("ess"),
            "coverage": best.get("coverage"),
            "cluster": zs.cluster,
            "n_clusters": zs.n_clusters,
            "rows_used": zs.diagnostics.get("rows_used"),
            "step5_method": zs.diagnostics.get("step5_method", cfg_step5),
            "action_map": action_map_name(policy.clipped),
            "obs_mean": [float(v) for v in policy.obs_mean.tolist()],
            "obs_var": [float(v) for v in policy.obs_var.tolist()],
            "source_zone": jsonable(row.get("zone")),
            "variant": jsonable(row.get("variant")),
            "diversity_weight": jsonable(row.get("diversity_weight")),
            "top_k": [r.to_dict() for r in zs.top_k],
            "check_max_abs_diff": err,
        }

    cfg = sel.config
    manifest = {
        "format": EXPORT_FORMAT,
        "building": sel.building,
        "created_utc": created_utc,
        "code_version": code_version,
        "selection": {
            "created_utc": sel.created_utc,
            "code_version": sel.code_version,
            "logs": jsonable(sel.logs),
            "library": jsonable(sel.library),
        },
        "input": {"name": "obs", "dtype": "float32", "shape": ["N", STATE_DIM]},
        "output": {"name": "action", "dtype": "float32", "shape": ["N", 1]},
        "state_names": list(STATE_NAMES),
        "state_units": dict(STATE_UNITS),
        "action": {
            "name": "vav_min_flow_fraction",
            "unit": "fraction of the maximum air flow",
            "low": ACTION_LOW,
            "high": ACTION_HIGH,
            "formula": f"{ACTION_LOW} + {ACTION_SPAN:g} * sigmoid(actor(normalised obs))",
            "formula_clip": f"{ACTION_LOW} + {ACTION_SPAN:g} * (clip(actor(normalised obs), -1, 1) + 1) / 2",
            "formula_of_zone": "the zone's action_map: sigmoid -> formula, clip -> formula_clip",
            "floor": "a zone's 'floor' (its ventilation floor, the building model's own minimum fraction) is applied "
            "inside its model: action = max(action, floor); a zone with 'fixed_fraction' holds that constant; "
            "a zone whose floor is null has a scheduled minimum: the runtime must not go below the building's "
            "own minimum of the step",
        },
        "normalisation": {
            "formula": f"clip((obs - obs_mean) / sqrt(obs_var + {OBS_EPS:g}), -{OBS_CLIP:g}, {OBS_CLIP:g})",
            "eps": OBS_EPS,
            "clip": OBS_CLIP,
            "included_in_model": True,
        },
        "method_pair": {"step3": cfg.step3_method, "step5": cfg.step5_method},
        "reward": cfg.reward,
        "options": cfg.to_dict(),
        "onnx": {
            "opset": ONNX_OPSET,
            "exporter": f"torch.onnx.export (TorchScript, torch {torch.__version__})",
            "checked_with": f"onnxruntime {ort.__version__}",
            "tolerance": EXPORT_TOLERANCE,
        },
        "zones": zones_out,
        "validation": checked["manifest"],
    }
    first = wanted[0]
    readme = _README.format(
        fmt=EXPORT_FORMAT,
        rule="=" * (len("bsel policy export ()") + len(EXPORT_FORMAT)),
        building=sel.building or "(not given)",
        created=sel.created_utc,
        code=sel.code_version,
        step3=cfg.step3_method,
        step5=cfg.step5_method,
        reward=cfg.reward,
        exported=created_utc,
        exporter=code_version,
        states="\n".join(f"                 {i}  {n:<20} {STATE_UNITS[n]}" for i, n in enumerate(STATE_NAMES)),
        low=ACTION_LOW,
        high=ACTION_HIGH,
        zipname=Path(out_zip).name,
        zone=first,
    )

    out = Path(out_zip)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("manifest.json", json.dumps(manifest, indent=2, allow_nan=False) + "\n")
            zf.writestr("README.txt", readme)
            zf.writestr("selection.json", sel.to_json())
            for name, model in models.items():
                zf.writestr(name, model)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out
