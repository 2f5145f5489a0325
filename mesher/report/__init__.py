"""report.html: the mesh stage's page for a person (an interactive 3D view of the mesh,
the summary, the per-plate table, plots, the worst elements, the repair's fixes).

    from mesher.report import REPORT_HTML, write_report
    write_report(mesh, report, folder / REPORT_HTML, manifest=manifest, repair=repair_report)

The page is self-contained: its script (viewer.js) and style (report.css) are this
package's data, inlined; it loads nothing from the network.
"""
from .html import REPORT_HTML, report_html, write_report

__all__ = ["REPORT_HTML", "report_html", "write_report"]
