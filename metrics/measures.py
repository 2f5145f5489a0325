"""The mesh-level measures, declared once: every summary, table and report reads this.

A new measure is one `Measure` here (and its computation in `quality.py`); the CLI
summaries, the batch table, the bench and the reports pick it up from `PAPER` or
`MEASURES` by key.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Measure:
    key: str
    """Key in `quality_summary()`'s result."""
    label: str
    """Short column label."""
    description: str
    digits: int
    higher_is_better: bool
    unit: str = ""
    short: str = ""
    """A few words for a summary row ("mean quad shape")."""

    def format(self, value) -> str:
        if value is None:
            return "-"
        return f"{value:.{self.digits}f}" if self.digits else f"{int(value)}"

    def better(self, a, b) -> bool:
        """Is `a` better than `b`?"""
        return a > b if self.higher_is_better else a < b


PAPER = (
    Measure("eta_bar", "eta_bar", "mean quad shape quality: 100 x mean of eta = 1 - (2/pi) max|pi/2 - angle|",
            1, True, "%", "mean quad shape"),
    Measure("xi", "xi", "share of elements that are quads with every angle in 80-100 deg", 1, True, "%",
            "quads 80-100 deg"),
    Measure("tau", "tau", "share of quads among the shell elements", 1, True, "%", "quad share"),
    Measure("delta", "delta", "share of irregular elements (quad aspect > 3, tria aspect >= 5, an angle "
            "below 10 or above 170 deg, folded)", 2, False, "%", "irregular"),
    Measure("n_elements", "|T|", "shell elements (quads + triangles)", 0, False, "", "quads + trias"),
)
"""The seed paper's measures (Grubisic et al. 2022, Table 1), in its order."""

WORST = (
    Measure("min_angle_deg", "min angle", "smallest element angle", 1, True, "deg"),
    Measure("max_angle_deg", "max angle", "largest element angle", 1, False, "deg"),
    Measure("max_warp_deg", "max warp", "largest quad warping", 1, False, "deg"),
    Measure("n_rule_violations", "rule violations", "elements breaking a class rule (quad angle outside 45-135, "
            "quad aspect > 3, tria aspect > 5, warp > 10 deg)", 0, False),
)
"""Worst-element measures: what a class surveyor looks at beside the means."""

MEASURES = {m.key: m for m in PAPER + WORST}
