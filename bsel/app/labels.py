"""Plain words for what the pages show: a policy id as the engineer reads it, the method glossary, and the number
formats of the charts (pure functions; no Streamlit here)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import pandas as pd

from bsel.selection.assignment import fixed_fraction

__all__ = [
    "ENERGY_FORMAT",
    "JARGON",
    "METHOD_GLOSSARY",
    "assignment_label",
    "plain_verdict",
    "policy_label",
    "policy_labels",
    "refinement_start_label",
    "unlabelled_jargon",
]

#: Plotly number format of energies (kWh) on axes, hovers and bar labels: thousands separated, one decimal, never
#: an SI prefix (plotly's default writes 0.122 kWh as "122m").
ENERGY_FORMAT = ",.1f"

#: Method and step names of the Rankings page -> one line for an engineer.
METHOD_GLOSSARY: dict[str, str] = {
    "step 3": "ranks the clusters of policies that act alike by the mean score of a few representatives of each "
    "(GK by default) and keeps the best cluster.",
    "step 5": "ranks the policies of the kept cluster; the best is the zone's pick ('auto': SNIPW where the logs "
    "explore, SNIP* otherwise).",
    "IPW": "inverse probability weighting: the mean logged reward, each row weighted by how likely the policy was to "
    "take the logged action relative to the building's controller. On logs that never explore every policy gets "
    "the same weights and the same score: it cannot rank them.",
    "SNIPW": "self-normalised IPW: the weighted mean with the weights scaled to sum to one (steadier than IPW, the "
    "same blind spot on logs without exploration).",
    "GK": "Gaussian-kernel IPW: a logged row counts for a policy by how close the policy's own action lies to the "
    "logged action; read it with its coverage.",
    "GN*": "gradient norm: how strongly the logged data, re-weighted for the policy, pull the weights of its "
    "network (a zero-cost proxy, larger = better; not an energy value).",
    "SNIP*": "the gradient times the weights, summed (a zero-cost proxy like GN*, larger = better).",
    "ESS": "effective sample size: how many logged rows the score effectively rests on once each row is weighted "
    "by how likely the policy was to take the logged action; a small share of the rows means the score rests on a "
    "few of them.",
    "coverage": "the share of the logged rows whose logged action lies close enough to the policy's own action "
    "for the row to count in its score.",
}

#: Terms of the method (and raw names of the code) a page may show only next to the plain words that say what they
#: are: term -> those plain words, ``None`` for a term no page may show at all (a code name, or words that have
#: plain ones). The browser test checks every page against this table; most pages show the words alone.
JARGON: dict[str, str | None] = {
    "method B auto": None,
    "importance weights": "weighted by how likely the policy was to take the logged action",
    "kernel (or bin)": "close enough to the policy's own action",
    "(zone, method) pairs": None,
    "min-max normalised": "scaled from 0 (lowest score in this zone) to 1 (highest)",
    "objective value": "energy plus the comfort weight times the discomfort",
    "K-Means inertia": "spread of the policies within their clusters",
    "PC 1": "the direction in which the policies' actions differ most",
    "diversity_weight": None,
}


def unlabelled_jargon(text: str) -> list[str]:
    """The terms of :data:`JARGON` that ``text`` (what a page shows) holds without their plain words (or at all,
    for a term without plain words of its own)."""
    return sorted(term for term, words in JARGON.items() if term in text and (words is None or words not in text))


def refinement_start_label(start: str | None) -> str:
    """Where the refinement's search began, in words: ``"selected"`` -> ``"the selected assignment"``,
    ``"uniform 0.30"`` -> ``"the same fraction 0.30 in every zone"``, ``"default"`` -> ``"the building's own
    controller"``."""
    text = str(start or "")
    if text == "selected":
        return "the selected assignment"
    if text == "default":
        return "the building's own controller"
    if text.startswith("uniform "):
        return f"the same fraction {text.removeprefix('uniform ')} in every zone"
    return text or "an unrecorded start"


def _num(value: Any) -> str | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return f"{v:g}" if math.isfinite(v) else None


def policy_label(policy_id: str | None, meta: Mapping[str, Any] | None = None) -> str:
    """A policy as an engineer reads it: ``"base policy trained for Core_mid, diversity weight 1, seed 0"`` from
    its manifest row ``meta`` (``zone``, ``variant``, ``diversity_weight``, ``seed``); ``"constant fraction 0.30"``
    for ``"fixed:0.3"``; ``"the building's own controller"`` for ``None``; the id itself without metadata."""
    if policy_id is None:
        return "the building's own controller"
    constant = fixed_fraction(policy_id)
    if constant is not None:
        return f"constant fraction {constant:.2f}"
    if not meta:
        return str(policy_id)
    variant = meta.get("variant")
    zone = meta.get("zone")
    head = f"{variant} policy" if isinstance(variant, str) and variant else "policy"
    parts = [head + (f" trained for {zone}" if isinstance(zone, str) and zone else "")]
    w, seed = _num(meta.get("diversity_weight")), _num(meta.get("seed"))
    if w is not None:
        parts.append(f"diversity weight {w}")
    if seed is not None:
        parts.append(f"seed {seed}")
    return ", ".join(parts)


def policy_labels(manifest: pd.DataFrame) -> dict[str, str]:
    """Policy id -> :func:`policy_label` for every policy of a library manifest."""
    cols = [c for c in ("zone", "variant", "diversity_weight", "seed") if c in manifest.columns]
    return {
        str(row["policy_id"]): policy_label(str(row["policy_id"]), {c: row[c] for c in cols})
        for row in manifest[["policy_id", *cols]].to_dict("records")
    }


def assignment_label(assignment: Mapping[str, str | None]) -> str:
    """An assignment in a few words: ``"3 of 15 zones with a policy, 1 with a constant fraction"``."""
    n = len(assignment)
    constants = sum(p is not None and fixed_fraction(p) is not None for p in assignment.values())
    policies = sum(p is not None for p in assignment.values()) - constants
    if policies == 0 and constants == 0:
        return f"the building's own controller in all {n} zones"
    text = f"{policies} of {n} zones with a policy"
    return text + (f", {constants} with a constant fraction" if constants else "")


#: Store column names the verdicts' texts may name -> the words the pages use.
_PLAIN_KPIS = {
    "objective_energy": "objective energy (kWh-equivalent)",
    "total_kwh": "HVAC energy",
    "discomfort_kh": "discomfort",
}


def plain_verdict(text: str) -> str:
    """A verdict's text with the KPI column names it may carry (``total_kwh``) in words."""
    for key, words in _PLAIN_KPIS.items():
        text = text.replace(key, words)
    return text
