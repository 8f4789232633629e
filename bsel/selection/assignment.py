"""A per-zone policy assignment as a typed record, for assignments made without a selection's evidence.

What a selection deploys is :meth:`bsel.selection.Selection.to_assignment`; an :class:`Assignment` is also what
the best policies by ground truth ("Best GT"), a guard's leave-one-zone-out candidates or an oracle's picks are.
Validation and rotation take either record (both answer :meth:`Assignment.assignment`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

__all__ = ["Assignment"]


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

    def without(self, zone: str) -> Assignment:
        """The same assignment with ``zone`` handed back to the default controller."""
        return Assignment({**self.policies, zone: None})
