"""The plan's settings: how sizes are chosen and which faces are structured.

Each default is defined here once; `PlanSettings.replace_from` takes overrides
by name and refuses unknown names or values of the wrong kind.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from ..engines.base import SettingsError

TRANSFINITE_MODES = ("none", "strips", "all")
RELOCATE_MODES = ("none", "free", "all")


@dataclass(frozen=True)
class PlanSettings:
    transfinite: str = "all"
    """Which 4-cornered faces are structured: "all", "strips" (web strips only) or "none"."""
    size_rule: float | None = 1.15
    """Global size = manifest target x this (None: the manifest target itself). The
    manifest's target is the legacy DistancesForMeshSize max; structured faces and
    strips keep elements near it."""
    width_fraction: float = 0.3
    """The global size is at most this fraction of the typical plate width (the
    area-weighted 25th percentile of 2 x area / perimeter over the non-web faces):
    models of small or narrow plates need several elements across them for the
    interior to recover from skewed corners. 0 turns the cap off."""
    strip_aspect: float = 2.5
    """Web strip elements are up to this many strip heights long (aspect ratio <= 3 is the rule)."""
    skewed_size: float = 1.0
    """Size factor on faces whose outline is not a good quad (eta < skewed_eta, or not
    four-cornered): finer elements let the interior recover from the corners."""
    skewed_eta: float = 0.8
    notched_size: float = 0.0
    """Web strips cut by an opening: size at most this x 2 area / perimeter (0: off)."""
    ligament_aspect: float = 2.5
    """Web strips notched by an opening: elements at most this many times the narrowest
    ligament (between the opening and the strip's far edge) long, so that the quads along
    the ligament keep an aspect ratio under 3 (0: off)."""
    align_ligaments: bool = True
    """A notched strip's far edge whose ligament runs along a straight side of the opening,
    where its count does not put a node just outside each end of the ligament, gets the
    least count (up to 3 more) that does (`make.aligned_far_sides`, `sizes.aligned_count`),
    where no face meshed free shares that count. Measured: grid_4x4 eta_bar 97.36 ->
    97.41, xi 92.33 -> 92.90, tau 98.12 -> 98.94, quads outside 45-135 64 -> 0, |T| +4%;
    every other model as it was (deck_panel's such edges run on into free flanges)."""
    smooth_notches: bool = False
    """Web strips notched by an opening with no straight side across the strip (a slot's
    or a circle's half, meeting the split line square) get exact counts too, with as many
    segments round the opening and beside it as on the far side (no fan). Off: measured,
    deck_panel's slots lose their 12 triangles (tau 96.83 -> 97.29) but the element from
    the split line to the ligament's end is 108 x 33 mm (aspect 3.27, delta 0.16 -> 0.64),
    and round holes get more triangles (double_bottom tau 97.71 -> 96.70, G2 98.75 -> 97.55)."""
    aligned_notches_only: bool = True
    """Exact counts (`notched_side_share`) only for notched strips whose far side puts a
    node within a ligament's height outside each end of a straight ligament
    (`make.far_side_aligned`). Where it does not, the element from the far side to the
    ligament's end has to take the material's angle round the opening's corner: on
    deck_panel's 400 x 150 holes (far side 7 x 86 mm, the ends at 150 mm, 21 mm past a
    node) that element had 167.7 degrees."""
    notched_rows: bool = False
    """Web strips notched by an opening meshed as one structured row (`structured.notch_layout`)
    instead of free. Off: measured, it removes the triangles there (double_bottom tau 96.1 ->
    97.0, deck_panel 96.8 -> 97.3) but the elements at the opening's ends are kites (26.6 and
    170.3 degrees on double_bottom, delta 1.12 -> 2.14) and G2 gets 10% more elements."""
    notched_side_share: float = 0.0
    """Web strips notched by an opening whose straight side runs across the strip for at
    least this share of the strip's height (a rounded rectangle's side; `structured.
    steep_opening_edge`) get exact counts on the opening's edges and the split-line
    pieces beside it (`counts.notched_divisions`), where `aligned_notches_only` lets
    them; other notched strips keep the counts the mesher gives them. Measured (gmsh-pp;
    eta_bar, tau, delta): 0.3 gave double_bottom 94.11 -> 94.20, 96.07 -> 97.71, 1.12 ->
    0.00 and G1 96.97 -> 97.00, 98.37 -> 98.41, 0.11 -> 0.06. 0 (every such side) gave
    deck_panel four quads of 167.7 degrees until `aligned_notches_only` (their far sides
    are not aligned); with it, 0 and 0.3 give the same meshes on G1, G2, W1 and the
    fixtures but grid_4x4, whose 25 mm sides with aligned far sides then close their rows.
    A value above 2 turns the step off."""
    corner_angle: float = 30.0
    """A boundary vertex is a corner where the direction turns by more than this (deg)."""
    structured_min_eta: float = 0.8
    """Non-web faces whose outline eta is below this are not structured (and count
    as "skewed" for the algorithm choice)."""
    narrow_aspect: float = 2.5
    """Structured faces narrower than the element size: elements up to this many widths long."""
    inflation_limit: float = 1.5
    """A count class raised above this x its natural count drops the faces that raised it."""
    skew_limit: float = 20.0
    """Structured faces whose opposite sides' nodes are offset by more than tan(this) x
    the width are left unstructured (deg)."""
    aspect_limit: float = 3.0
    """Structured (non-web) faces whose corner elements would be longer than this
    many times their width are left unstructured (0: off)."""
    narrow_size: bool = False
    """Narrow 4-sided faces left unstructured: point sizes down to their width."""
    relocate: str = "all"
    """Which faces get their inner nodes moved after meshing so that their quads' corners
    come near 90 degrees (`mesher.relocate`): "all" (every face but the web strips, the
    structured faces one element across and the structured rectangles whose grid is
    square: `make.relocated_faces`), "free" (only those meshed unstructured), "none".
    Measured (gmsh-pp, eta_bar / xi): W1 92.73 / 74.10 -> 94.08 / 84.16 ("free": 93.85 /
    82.52), G1 97.36 / 92.38 -> 97.67 / 94.48, deck_panel 95.89 / 86.58 -> 96.15 / 90.83;
    G2 gains less, the other fixtures and the grids are unchanged, none loses."""

    def replace_from(self, values: dict[str, Any]) -> "PlanSettings":
        """These settings with `values` (name -> value) put in; unknown names refused."""
        known = {f.name: f for f in fields(self)}
        changes = {}
        for name, value in values.items():
            if name not in known:
                raise SettingsError(f"unknown plan setting {name!r} (known: {', '.join(sorted(known))})")
            changes[name] = _checked(name, value, getattr(self, name))
        return replace(self, **changes)


def _checked(name: str, value: Any, default: Any) -> Any:
    if name == "transfinite":
        if value not in TRANSFINITE_MODES:
            raise SettingsError(f"setting transfinite={value!r} is not one of {', '.join(TRANSFINITE_MODES)}")
        return value
    if name == "relocate":
        if value not in RELOCATE_MODES:
            raise SettingsError(f"setting relocate={value!r} is not one of {', '.join(RELOCATE_MODES)}")
        return value
    if name in ("narrow_size", "notched_rows", "align_ligaments", "aligned_notches_only", "smooth_notches"):
        return bool(value)
    if name == "size_rule" and value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SettingsError(f"setting {name}={value!r} must be a number")
    if name == "size_rule":
        return value  # kept as given: the report's size source quotes it
    return float(value)
