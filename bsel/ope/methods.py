"""The OPE method names, their aliases and their display labels: the one list every layer (estimators,
selection, CLI, app) reads."""

from __future__ import annotations

__all__ = ["METHODS", "METHOD_LABELS", "canonical_method", "method_label"]

#: Method names, in the thesis's order.
METHODS: tuple[str, ...] = ("ipw", "snipw", "gk", "gn", "snip")
#: Method name -> label shown in tables, charts and the app.
METHOD_LABELS: dict[str, str] = {
    "ipw": "IPW",
    "snipw": "SNIPW",
    "gk": "GK",
    "gn": "GN*",
    "snip": "SNIP*",
    "auto": "auto (SNIP*, or SNIPW on exploring logs)",  # method B chosen per zone, bsel.selection.config
}
_ALIASES = {"gn*": "gn", "snip*": "snip", "gradnorm": "gn", "sn-ipw": "snipw", "sipw": "snipw", "kernel": "gk"}


def canonical_method(method: str) -> str:
    """``"ipw" | "snipw" | "gk" | "gn" | "snip"`` for a method name or alias (case-insensitive)."""
    key = str(method).strip().lower()
    key = _ALIASES.get(key, key)
    if key not in METHODS:
        raise ValueError(f"unknown OPE method {method!r}; choose one of {METHODS} (or 'gn*', 'snip*')")
    return key


def method_label(method: str) -> str:
    """The display label of a method name (the name itself when it is not one of :data:`METHODS`)."""
    return METHOD_LABELS.get(method, method)
