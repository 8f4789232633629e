"""The library's sets: one home for their names, folders and the rule that picks one for an objective.

The shipped library holds two sets of the same grid (4 variants x 4 diversity weights x 2 seeds x 15 zones of
building A), trained for different objectives:

- ``heating``: the thesis set, trained on the thesis reward (minus the zone's reheat, kWh); kept unchanged for
  reproducing the thesis (``policy_library/``).
- ``site``: trained for the whole-building objective ``site`` (every HVAC end use and carrier, 1 kWh per kWh,
  plus the comfort weight), with runs started in both basins of that objective on A (``policy_library/site/``).

Selection uses the set of the chosen objective by default (:func:`default_set`) and can use several
(``--library-set heating,site``), combined by :meth:`PolicyLibrary.combine` with ids prefixed by the set's name.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

from bsel.objective import DEFAULT_OBJECTIVE, THESIS_OBJECTIVES, canonical_objective_name
from bsel.policies.library import DEFAULT_LIBRARY_DIR, PolicyLibrary

__all__ = [
    "ALL_SETS",
    "LIBRARY_SETS",
    "default_set",
    "load_library_folders",
    "load_library_sets",
    "parse_library_sets",
    "set_folders",
    "sets_of_record",
]

#: Set name -> folder. The name of a set is the objective it was trained for.
LIBRARY_SETS: dict[str, Path] = {"heating": DEFAULT_LIBRARY_DIR, "site": DEFAULT_LIBRARY_DIR / "site"}
#: What ``--library-set all`` means.
ALL_SETS = "all"


def default_set(objective: str) -> str:
    """The set trained for ``objective``: the set of that name, else ``site`` for a whole-building objective
    (source, cost, carbon) and ``heating`` for a thesis reward (``heating+cooling``)."""
    name = canonical_objective_name(objective)
    if name in LIBRARY_SETS:
        return name
    return "heating" if name in THESIS_OBJECTIVES else "site"


def parse_library_sets(text: str | Sequence[str] | None, objective: str = DEFAULT_OBJECTIVE) -> tuple[str, ...]:
    """Set names from ``--library-set`` (comma-separated, or ``all``); empty or None: :func:`default_set`.

    Raises ``ValueError`` naming an unknown set and the known ones.
    """
    items = [x.strip() for x in (text.split(",") if isinstance(text, str) else text or ()) if x.strip()]
    if not items:
        return (default_set(objective),)
    if items == [ALL_SETS]:
        return tuple(LIBRARY_SETS)
    unknown = [x for x in items if x not in LIBRARY_SETS]
    if unknown:
        raise ValueError(f"unknown library set(s) {unknown}; known: {', '.join(LIBRARY_SETS)} (or {ALL_SETS})")
    return tuple(dict.fromkeys(items))


def set_folders(names: Iterable[str]) -> tuple[tuple[str, str], ...]:
    """``(name, folder)`` of each named set, the plain form the app's tasks carry."""
    return tuple((name, str(LIBRARY_SETS[name])) for name in names)


def load_library_folders(folders: Iterable[tuple[str, str | Path]], loader=PolicyLibrary.load) -> PolicyLibrary:
    """The libraries of ``(name, folder)`` pairs as one library (:meth:`PolicyLibrary.combine`); a folder that is
    a named set's (:data:`LIBRARY_SETS`) counts as that set. ``loader`` loads one folder (the app passes its
    cached loader). ``LibraryError`` names a folder that is missing or unreadable."""
    libraries = {}
    for name, folder in folders:
        is_set = LIBRARY_SETS.get(name) == Path(folder)
        libraries[name] = loader(folder).named(name, (name,) if is_set else ())
    return PolicyLibrary.combine(libraries)


def load_library_sets(names: Iterable[str]) -> PolicyLibrary:
    """The named sets as one library (a single set as it is, named after the set)."""
    return load_library_folders(set_folders(names))


def sets_of_record(record: dict | None) -> tuple[str, ...]:
    """The sets a selection's ``library`` record was made from; records from before sets were recorded name the
    thesis set (the only one then)."""
    sets = (record or {}).get("sets")
    return tuple(sets) if sets else ("heating",)
