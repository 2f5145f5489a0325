"""The seed paper's figures for its reference geometries (Grubisic, Lacmanovic, Tambaca,
Algorithms 2022), shown beside a report's own when the model is one of them.

Table 1: the paper's preconditioned Packing-of-Parallelograms algorithm; Table 2: full
recombination with smoothing. Values as printed: eta_bar, xi, tau, delta (%), |T|.
"""
from __future__ import annotations

KEYS = ("eta_bar", "xi", "tau", "delta", "n_elements")

TABLE1 = {
    "G1": (93, 80, 96, 1.77, 11916),
    "G2": (91, 67, 90, 2.11, 6549),
    "W1": (91, 61, 89, 1.70, 5405),
}
TABLE2 = {
    "G1": (86, 67, 99.8, 15.45, 19489),
    "G2": (78, 52, 99.9, 31.54, 13386),
    "W1": (82, 49, 99.5, 8.05, 10504),
}

TARGETS = {"eta_bar": (">=", 94.0), "xi": (">=", 80.0), "tau": (">=", 97.0), "delta": ("<=", 1.0)}
"""The project's targets for the paper's measures (beating Tables 1 and 2 at once)."""
MAX_ELEMENTS_FACTOR = 1.3
"""|T| at most this many times Table 1's, on a reference geometry."""


def reference_figures(model: str | None) -> dict | None:
    """{"table1": {key: value}, "table2": {...}} for a reference model (by name), else None."""
    name = (model or "").strip()
    if name not in TABLE1:
        return None
    return {"table1": dict(zip(KEYS, TABLE1[name])), "table2": dict(zip(KEYS, TABLE2[name]))}
