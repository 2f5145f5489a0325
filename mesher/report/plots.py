"""The report's plots as inline SVG (no script, no library): histograms of the element
measures with the rule limits drawn across them, and the plates sorted by quality."""
from __future__ import annotations

import math
from html import escape

import numpy as np

WIDTH, HEIGHT = 460, 200
LEFT, RIGHT, TOP, BOTTOM = 46, 10, 22, 34
SERIES_COLOURS = ("#3b6fb6", "#d9822b")
LIMIT_COLOUR = "#c0392b"


def _frame(title: str, body: list[str], x_label: str) -> str:
    return (f'<svg class="plot" viewBox="0 0 {WIDTH} {HEIGHT}" width="{WIDTH}" height="{HEIGHT}" '
            f'xmlns="http://www.w3.org/2000/svg" role="img" aria-label="{escape(title)}">'
            f'<text x="{LEFT}" y="14" class="plot-title">{escape(title)}</text>'
            + "".join(body)
            + f'<text x="{(LEFT + WIDTH - RIGHT) / 2:.0f}" y="{HEIGHT - 4}" text-anchor="middle" '
              f'class="plot-label">{escape(x_label)}</text></svg>')


def histogram(title: str, x_label: str, edges: np.ndarray, series: list[tuple[str, np.ndarray]],
              limits: list[tuple[float, str]], overflow: str | None = None) -> str:
    """Bars of each series' counts over the bins `edges` (values above the last edge in
    one more bin named `overflow`), side by side, on a log scale (a handful of bad
    elements beside thousands of good ones stays visible), and a vertical line per limit."""
    edges = np.asarray(edges, dtype=np.float64)
    counted = []
    for name, values in series:
        values = np.asarray(values, dtype=np.float64)
        values = values[np.isfinite(values) | (values > 0)]
        inside = np.histogram(np.clip(values, edges[0], edges[-1]), bins=edges)[0]
        if overflow is not None:
            inside[-1] -= int(np.count_nonzero(values > edges[-1]))
            inside = np.append(inside, np.count_nonzero(values > edges[-1]))
        counted.append((name, inside))
    n_bins = len(edges) - 1 + (overflow is not None)
    top = max([int(c.max()) for _, c in counted if len(c)] + [1])
    plot_w, plot_h = WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM
    bin_w = plot_w / n_bins
    span = edges[-1] - edges[0]

    def x_of(value: float) -> float:
        return LEFT + (value - edges[0]) / span * (plot_w - (bin_w if overflow is not None else 0))

    scale = math.log10(top + 1)

    def height(count: int) -> float:
        return math.log10(count + 1) / scale * plot_h

    body = [f'<line x1="{LEFT}" y1="{TOP + plot_h}" x2="{WIDTH - RIGHT}" y2="{TOP + plot_h}" class="axis"/>',
            f'<text x="{LEFT - 4}" y="{TOP + plot_h}" text-anchor="end" class="plot-tick">0</text>']
    decade = 10 if top >= 10 else 1
    while decade <= top:
        y = TOP + plot_h - height(decade)
        body.append(f'<line x1="{LEFT - 2}" y1="{y:.1f}" x2="{WIDTH - RIGHT}" y2="{y:.1f}" class="grid"/>'
                    f'<text x="{LEFT - 4}" y="{y + 3:.1f}" text-anchor="end" class="plot-tick">{decade:,}</text>')
        decade *= 10
    width = bin_w / len(counted)
    for k, (name, counts) in enumerate(counted):
        for b, count in enumerate(counts.tolist()):
            if not count:
                continue
            h = max(height(count), 1.0)
            lo = edges[b] if b < len(edges) - 1 else edges[-1]
            hi = edges[b + 1] if b < len(edges) - 1 else None
            where = f"{lo:g}-{hi:g}" if hi is not None else f"above {lo:g}"
            body.append(f'<rect x="{LEFT + b * bin_w + k * width:.1f}" y="{TOP + plot_h - h:.1f}" '
                        f'width="{max(width - 0.5, 0.5):.1f}" height="{h:.1f}" fill="{SERIES_COLOURS[k % 2]}">'
                        f'<title>{escape(name)} {where}: {count:,}</title></rect>')
    for value, label in limits:
        x = x_of(value)
        body.append(f'<line x1="{x:.1f}" y1="{TOP}" x2="{x:.1f}" y2="{TOP + plot_h}" stroke="{LIMIT_COLOUR}" '
                    f'stroke-dasharray="3,2"/><text x="{x + 2:.1f}" y="{TOP + 9}" class="plot-limit">'
                    f'{escape(label)}</text>')
    ticks = np.linspace(edges[0], edges[-1], 5)
    for t in ticks.tolist()[:-1] if overflow is not None else ticks.tolist():
        body.append(f'<text x="{x_of(t):.1f}" y="{TOP + plot_h + 12}" text-anchor="middle" '
                    f'class="plot-tick">{t:g}</text>')
    if overflow is not None:
        body.append(f'<text x="{WIDTH - RIGHT}" y="{TOP + plot_h + 12}" text-anchor="end" '
                    f'class="plot-tick">{edges[-1]:g} {escape(overflow)}</text>')
    if len(counted) > 1:
        for k, (name, _) in enumerate(counted):
            x = WIDTH - RIGHT - 150 + k * 75
            body.append(f'<rect x="{x}" y="6" width="9" height="9" fill="{SERIES_COLOURS[k % 2]}"/>'
                        f'<text x="{x + 12}" y="14" class="plot-tick">{escape(name)}</text>')
    return _frame(title, body, x_label + " (counts on a log scale)")


def sorted_plates(rows: list[dict], limit: float | None = None) -> str:
    """Each plate's eta_bar, worst first: a bar per plate (a line for many plates)."""
    values = sorted(((r["eta_bar"], r["plate"]) for r in rows if r["eta_bar"] is not None))
    plot_w, plot_h = WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM
    body = [f'<line x1="{LEFT}" y1="{TOP + plot_h}" x2="{WIDTH - RIGHT}" y2="{TOP + plot_h}" class="axis"/>',
            f'<text x="{LEFT - 4}" y="{TOP + 4}" text-anchor="end" class="plot-tick">100</text>',
            f'<text x="{LEFT - 4}" y="{TOP + plot_h}" text-anchor="end" class="plot-tick">0</text>']
    n = len(values)
    if n:
        step = plot_w / n
        if n <= 400:
            for k, (eta, plate) in enumerate(values):
                h = max(eta / 100 * plot_h, 1.0)
                body.append(f'<rect x="{LEFT + k * step:.2f}" y="{TOP + plot_h - h:.1f}" '
                            f'width="{max(step - 0.3, 0.3):.2f}" height="{h:.1f}" fill="{SERIES_COLOURS[0]}">'
                            f'<title>plate {plate}: eta_bar {eta:.1f}</title></rect>')
        else:
            points = " ".join(f"{LEFT + (k + 0.5) * step:.1f},{TOP + plot_h - eta / 100 * plot_h:.1f}"
                              for k, (eta, _) in enumerate(values))
            body.append(f'<polyline points="{points}" fill="none" stroke="{SERIES_COLOURS[0]}"/>')
        body.append(f'<text x="{LEFT}" y="{TOP + plot_h + 12}" class="plot-tick">worst: plate {values[0][1]} '
                    f'({values[0][0]:.1f})</text>')
    if limit is not None:
        y = TOP + plot_h - limit / 100 * plot_h
        body.append(f'<line x1="{LEFT}" y1="{y:.1f}" x2="{WIDTH - RIGHT}" y2="{y:.1f}" stroke="{LIMIT_COLOUR}" '
                    f'stroke-dasharray="3,2"/><text x="{WIDTH - RIGHT - 2}" y="{y - 2:.1f}" text-anchor="end" '
                    f'class="plot-limit">target {limit:g}</text>')
    return _frame(f"plates sorted by eta_bar ({n:,} plates with quads)", body, "plates, worst first")
