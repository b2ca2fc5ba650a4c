"""What the doctor says: one ``Finding`` per check, collected in a ``Report``.

``Report.to_json()`` is the ``kgn-viz doctor --json`` document (docs/doctor.md):
``{"file", "frame", "findings": [{"check", "severity", "message", "evidence": {...}, "fix": {...}}]}``.
Evidence and fix values are plain JSON (numbers, strings, lists, dicts); numpy scalars and
arrays are converted when a finding is made, so a report is always serialisable.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from kgn_viz.jsonout import finite_or_none

Severity = Literal["error", "warning", "info"]
SEVERITIES: tuple[str, ...] = ("error", "warning", "info")  # worst first
CHECKS: tuple[str, ...] = ("depth_units", "intrinsics", "registration", "missing_depth", "range", "table", "noise")


def plain(v):
    """``v`` as plain JSON data (``kgn_viz.jsonout.finite_or_none``: numpy to Python, non-finite floats to
    None), floats rounded to 6 significant digits so reports stay readable and stable."""
    return _round(finite_or_none(v))


def _round(v):
    if isinstance(v, dict):
        return {k: _round(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_round(x) for x in v]
    return float(f"{v:.6g}") if isinstance(v, float) else v


@dataclass(frozen=True)
class Finding:
    """One check's verdict: its name, how bad, what it saw (``evidence``) and what would correct it (``fix``)."""

    check: str
    severity: Severity
    message: str
    evidence: dict = field(default_factory=dict)
    fix: dict = field(default_factory=dict)  # empty: nothing to apply

    def __post_init__(self) -> None:
        if self.check not in CHECKS:
            raise ValueError(f"unknown check {self.check!r}; checks are {', '.join(CHECKS)}")
        if self.severity not in SEVERITIES:
            raise ValueError(f"severity must be one of {SEVERITIES}, got {self.severity!r}")
        object.__setattr__(self, "evidence", plain(dict(self.evidence)))
        object.__setattr__(self, "fix", plain(dict(self.fix)))

    def to_json(self) -> dict:
        return {"check": self.check, "severity": self.severity, "message": self.message,
                "evidence": dict(self.evidence), "fix": dict(self.fix)}


@dataclass(frozen=True)
class Report:
    """All findings on one frame of one file (``frame`` is the index in a recording or folder, else None)."""

    file: str | None
    frame: int | None
    findings: tuple[Finding, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "findings", tuple(self.findings))

    def to_json(self) -> dict:
        return {"file": self.file, "frame": self.frame, "findings": [f.to_json() for f in self.findings]}

    def get(self, check: str) -> Finding | None:
        """The finding of ``check`` (None when it did not run)."""
        return next((f for f in self.findings if f.check == check), None)

    def of(self, severity: str) -> list[Finding]:
        return [f for f in self.findings if f.severity == severity]

    @property
    def worst(self) -> str:
        """The worst severity in the report ('info' when empty)."""
        return next((s for s in SEVERITIES if self.of(s)), "info")

    @property
    def fixes(self) -> list[Finding]:
        """Findings that carry a fix, in check order."""
        return [f for f in self.findings if f.fix]
