"""Stiffener profiles and materials: what a rod's section is and what it is made of.

Pure data and arithmetic (no mesher state), so the manifest, the mesh builder and
every deck writer share one definition.

A profile is described in its own frame: y runs up the web, away from the plating
(y = 0 at the web's foot, where it touches the plate's face), z across it, towards
the side the flange points (angle, bulb). The web's centre line is z = 0.

- ``flat_bar``: h x tw;
- ``tee``: total height h, web thickness tw, flange bf x tf centred on the web;
- ``angle``: total height h, web thickness tw, flange bf (overall, web included) x tf
  on one side (z > 0);
- ``bulb`` (Holland profile, HP h x tw): treated as its equivalent angle (the
  classification societies' rule, e.g. DNV Pt.3 Ch.3): tf = h/9.2 - 2,
  bf = alpha (tw + h/6.7 - 2), alpha = 1.1 + (120 - h)^2/3000 for h <= 120, else 1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

PROFILE_SHAPES = ("flat_bar", "angle", "tee", "bulb")


@dataclass(frozen=True)
class Material:
    name: str
    E: float
    """Young's modulus, N/mm2."""
    nu: float
    rho: float
    """Density, t/mm3."""
    yield_stress: float | None = None
    """N/mm2; carried for the analyst, not used by a linear deck."""

    @property
    def G(self) -> float:
        return self.E / (2.0 * (1.0 + self.nu))


STEEL = Material("steel", 206000.0, 0.3, 7.85e-9)
"""The default material of every plate and rod."""


@dataclass(frozen=True)
class Profile:
    shape: str
    h: float
    """Overall height (mm), from the web's foot to the flange's top."""
    tw: float
    bf: float = 0.0
    tf: float = 0.0

    def label(self) -> str:
        if self.shape == "flat_bar":
            return f"FB {_g(self.h)}x{_g(self.tw)}"
        if self.shape == "bulb":
            return f"HP {_g(self.h)}x{_g(self.tw)}"
        kind = "T" if self.shape == "tee" else "L"
        return f"{kind} {_g(self.h)}x{_g(self.tw)}+{_g(self.bf)}x{_g(self.tf)}"


DEFAULT_PROFILE = Profile("flat_bar", 100.0, 10.0)
"""A rod without a profile: a 100 x 10 flat bar."""


def _g(x: float) -> str:
    return f"{x:g}"


def profile_problem(p: Profile) -> str | None:
    """What is wrong with a profile's dimensions (field: reason), or None."""
    if p.shape not in PROFILE_SHAPES:
        return f"shape: {p.shape!r} is not one of {', '.join(PROFILE_SHAPES)}"
    for name in ("h", "tw") + (("bf", "tf") if p.shape in ("tee", "angle") else ()):
        value = getattr(p, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            return f"{name}: {value!r} must be a positive number (mm)"
    if p.shape in ("tee", "angle"):
        if p.tf >= p.h:
            return f"tf: flange thickness {p.tf:g} must be below the height h {p.h:g}"
        if p.bf <= p.tw:
            return f"bf: flange width {p.bf:g} must exceed the web thickness tw {p.tw:g}"
    if p.shape == "bulb" and equivalent_angle(p).tf <= 0:
        return f"h: a bulb profile needs h > 18.4 mm (its equivalent flange thickness h/9.2 - 2), got {p.h:g}"
    return None


def equivalent_angle(p: Profile) -> Profile:
    """A bulb profile as the angle of the same height the rules put in its place."""
    alpha = 1.1 + (120.0 - p.h) ** 2 / 3000.0 if p.h <= 120.0 else 1.0
    return Profile("angle", p.h, p.tw, alpha * (p.tw + p.h / 6.7 - 2.0), p.h / 9.2 - 2.0)


def rectangles(p: Profile) -> list[tuple[float, float, float, float]]:
    """The profile as rectangles (z0, z1, y0, y1) in its own frame."""
    if p.shape == "bulb":
        p = equivalent_angle(p)
    half = p.tw / 2.0
    if p.shape == "flat_bar":
        return [(-half, half, 0.0, p.h)]
    web = (-half, half, 0.0, p.h - p.tf)
    if p.shape == "tee":
        return [web, (-p.bf / 2.0, p.bf / 2.0, p.h - p.tf, p.h)]
    return [web, (-half, p.bf - half, p.h - p.tf, p.h)]


@dataclass(frozen=True)
class SectionProperties:
    A: float
    y_c: float
    """Centroid's height above the web's foot."""
    z_c: float
    Iyy: float
    """About the centroidal axis parallel to the plating (bending out of the plate): the integral of (y - y_c)^2."""
    Izz: float
    """About the centroidal axis along the web: the integral of (z - z_c)^2."""
    Iyz: float
    """Product: the integral of (y - y_c)(z - z_c)."""
    J: float
    """Saint-Venant torsion constant: sum over the rectangles of a b^3/3 (1 - 0.63 b/a + 0.052 (b/a)^5) (Roark)."""


def section_properties(p: Profile) -> SectionProperties:
    rects = rectangles(p)
    area = sum((z1 - z0) * (y1 - y0) for z0, z1, y0, y1 in rects)
    y_c = sum((z1 - z0) * (y1 - y0) * (y0 + y1) / 2 for z0, z1, y0, y1 in rects) / area
    z_c = sum((z1 - z0) * (y1 - y0) * (z0 + z1) / 2 for z0, z1, y0, y1 in rects) / area
    iyy = izz = iyz = torsion = 0.0
    for z0, z1, y0, y1 in rects:
        b, d = z1 - z0, y1 - y0
        a_i = b * d
        dy, dz = (y0 + y1) / 2 - y_c, (z0 + z1) / 2 - z_c
        iyy += b * d**3 / 12 + a_i * dy * dy
        izz += d * b**3 / 12 + a_i * dz * dz
        iyz += a_i * dy * dz
        torsion += _rectangle_torsion(b, d)
    return SectionProperties(area, y_c, z_c, iyy, izz, iyz, torsion)


def _rectangle_torsion(b: float, d: float) -> float:
    long, short = max(b, d), min(b, d)
    r = short / long
    return long * short**3 / 3.0 * (1.0 - 0.63 * r + 0.052 * r**5)
