"""The provenance report of a trend import: where every output column came from, the gaps, the segments."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any

__all__ = ["ColumnProvenance", "GapRecord", "ImportReport"]


@dataclass(frozen=True)
class ColumnProvenance:
    """One output column of the imported logs.

    Attributes
    ----------
    column : the log column (``docs/LOG_FORMAT.md``).
    rule : how it was made, in words (resampling, conversion, formula).
    points : the trend points used, by zone / air loop / ``"building"``.
    filled_steps : steps (summed over zones) in which an input of it was filled across a short gap.
    spread_steps : steps in which a meter coarser than 15 minutes was spread.
    """

    column: str
    rule: str
    points: dict[str, list[str]] = field(default_factory=dict)
    filled_steps: int = 0
    spread_steps: int = 0


@dataclass(frozen=True)
class GapRecord:
    """A run of steps without samples of one point: filled (short) or where the logs were split (long)."""

    point: str
    start: str
    end: str
    steps: int
    action: str


@dataclass(frozen=True)
class ImportReport:
    """What a trend import read, made and left out (text for people, JSON for files).

    Attributes
    ----------
    files, point_map : the export files and the point map read.
    timezone : the IANA zone of offset-less timestamps; ``standard_offset_h`` its standard UTC offset (hours).
    segments : ``(first step, last step, steps)`` of each log written (a long gap splits the logs).
    columns : one :class:`ColumnProvenance` per column written.
    absent : ``column -> why`` for optional columns not written.
    gaps : every gap found.
    ignored_points : points of the export mapped to ``ignore``.
    model_only_zones : zone -> why its credit under the whole-building objectives (``site``, ``source``,
        ``cost``, ``carbon``: its share of the building's metered energy and its comfort term) cannot be computed
        from the imported points; such a zone's pick rests on the model alone (``bsel select`` says so too). A zone
        left out of the logs is named here with the points it lacks.
    """

    files: list[str]
    point_map: str
    timezone: str
    standard_offset_h: float
    segments: list[tuple[str, str, int]]
    columns: list[ColumnProvenance]
    absent: dict[str, str]
    gaps: list[GapRecord]
    ignored_points: list[str] = field(default_factory=list)
    model_only_zones: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2) + "\n"

    def to_text(self) -> str:
        files = (
            ", ".join(self.files)
            if len(self.files) <= 4
            else f"{len(self.files)} files ({self.files[0]} ... {self.files[-1]})"
        )
        lines = [
            f"Imported {files} with the point map {self.point_map}",
            f"time: offset-less timestamps read as {self.timezone}; written in standard time "
            f"(UTC{self.standard_offset_h:+g} h)",
        ]
        for k, (a, b, n) in enumerate(self.segments, start=1):
            lines.append(f"log {k}: {a} to {b} ({n} steps)")
        lines.append("columns:")
        for c in self.columns:
            extra = []
            if c.filled_steps:
                extra.append(f"{c.filled_steps} steps filled")
            if c.spread_steps:
                extra.append(f"{c.spread_steps} steps spread from a coarser meter")
            n_points = sum(len(v) for v in c.points.values())
            src = f" [{n_points} point{'s' if n_points != 1 else ''}]" if n_points else ""
            lines.append(f"  {c.column}: {c.rule}{src}" + (f" ({'; '.join(extra)})" if extra else ""))
        for col, why in self.absent.items():
            lines.append(f"  {col}: not written: {why}")
        if self.gaps:
            lines.append("gaps:")
            lines += [f"  {g.point}: {g.start} to {g.end} ({g.steps} steps) {g.action}" for g in self.gaps]
        if self.ignored_points:
            lines.append(f"ignored points: {', '.join(self.ignored_points)}")
        if self.model_only_zones:
            lines.append(
                "zones whose credit under the whole-building objectives rests on the model alone "
                f"({len(self.model_only_zones)}):"
            )
            by_reason: dict[str, list[str]] = {}
            for zone, why in self.model_only_zones.items():
                by_reason.setdefault(why, []).append(zone)
            lines += [f"  {', '.join(zones)}: {why}" for why, zones in by_reason.items()]
        return "\n".join(lines)
