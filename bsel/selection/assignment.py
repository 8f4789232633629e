"""A per-zone policy assignment as a typed record, for assignments made without a selection's evidence.

What a selection deploys is :meth:`bsel.selection.Selection.to_assignment`; an :class:`Assignment` is also what
the best policies by ground truth ("Best GT"), a guard's leave-one-zone-out candidates or an oracle's picks are.
Validation and rotation take either record (both answer :meth:`Assignment.assignment`).

A zone may also hold a constant minimum fraction instead of a library policy: the id ``"fixed:0.20"``
(:func:`fixed_id`, :func:`fixed_fraction`). The refinement in the target model and the per-zone reference
(:mod:`bsel.validation.refine`) produce such zones; every controller runs them as that constant.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

__all__ = ["FIXED_PREFIX", "Assignment", "fixed_fraction", "fixed_id", "is_library_id"]

#: The prefix of a constant fraction's id in an assignment.
FIXED_PREFIX = "fixed:"


def fixed_id(fraction: float) -> str:
    """The assignment id of a constant minimum fraction (``fixed_id(0.2) == "fixed:0.200"``)."""
    value = float(fraction)
    if not 0.0 < value <= 1.0:
        raise ValueError(f"a fixed minimum fraction must lie in (0, 1]; got {fraction}")
    return f"{FIXED_PREFIX}{value:.3f}"


def fixed_fraction(policy_id: str | None) -> float | None:
    """The constant fraction of a ``"fixed:F"`` id, ``None`` for a library id or ``None``; ``ValueError`` for a
    malformed fixed id."""
    if policy_id is None or not str(policy_id).startswith(FIXED_PREFIX):
        return None
    text = str(policy_id)[len(FIXED_PREFIX) :]
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"assignment id {policy_id!r}: expected 'fixed:' and a fraction, e.g. fixed:0.2") from None
    if not 0.0 < value <= 1.0:
        raise ValueError(f"assignment id {policy_id!r}: the fraction must lie in (0, 1]")
    return value


def is_library_id(policy_id: str | None) -> bool:
    """Whether an assignment id names a library policy (not ``None``, not a constant fraction)."""
    return policy_id is not None and not str(policy_id).startswith(FIXED_PREFIX)


@dataclass(frozen=True)
class Assignment:
    """Zone -> library ``policy_id``; ``None`` (or a zone it does not name): the building's own controller.

    Parameters
    ----------
    policies : ``{zone: policy_id | None}``; zone names as the building has them (matched without case by the
        controllers). Copied, so the record does not change with the mapping it was made from.
    """

    policies: Mapping[str, str | None] = field(default_factory=dict)

    def __post_init__(self) -> None:
        copied = {str(z): (None if p is None else str(p)) for z, p in dict(self.policies).items()}
        object.__setattr__(self, "policies", copied)

    def assignment(self) -> dict[str, str | None]:
        """Zone -> policy id (``None``: default controller), as for :meth:`bsel.selection.Selection.assignment`."""
        return dict(self.policies)

    def fixed(self) -> dict[str, float]:
        """Zone -> constant fraction of the zones that hold one (``"fixed:F"`` ids)."""
        return {z: f for z, p in self.policies.items() if (f := fixed_fraction(p)) is not None}

    def library_ids(self) -> list[str]:
        """The library policy ids the assignment uses, sorted, once each."""
        return sorted({p for p in self.policies.values() if is_library_id(p)})

    def replace(self, zone: str, policy_id: str | None) -> Assignment:
        """The same assignment with ``zone`` given ``policy_id`` (``None``: the default controller)."""
        return Assignment({**self.policies, zone: policy_id})

    def without(self, *zones: str) -> Assignment:
        """The same assignment with ``zones`` handed back to the default controller."""
        return Assignment({**self.policies, **{z: None for z in zones}})
