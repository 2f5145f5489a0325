"""batch-report.html: one self-contained page for a batch, made from its batch-summary.json.

One row per model (status, time, the paper's measures, the web cross-sections, the
quality flag, peak memory) linking to the model's own `<model>/report.html`; a click on
a column head sorts by it (and `batch-report.html#sort=tau`, `#sort=-tau` for descending,
opens it sorted). Our own inline CSS and JavaScript, nothing fetched: it opens
offline. The local and the cluster batch write it from the same summary.
"""
from __future__ import annotations

import html
import json
from pathlib import Path
from urllib.parse import quote

from .outputs import write_text

MODEL_REPORT = "report.html"
GOOD = ("ok", "flagged")

_STYLE = """
body{font:14px/1.4 system-ui,sans-serif;margin:1.5em;color:#222}
h1{font-size:1.3em;margin:0 0 .3em}
p.meta{color:#555;margin:.2em 0 1em}
table{border-collapse:collapse}
th,td{padding:.25em .6em;border-bottom:1px solid #ddd;text-align:right;white-space:nowrap}
th{background:#f3f3f3;cursor:pointer;user-select:none;position:sticky;top:0}
th.text,td.text{text-align:left}
th[aria-sort=ascending]::after{content:" \\25B2"}
th[aria-sort=descending]::after{content:" \\25BC"}
td.msg{text-align:left;white-space:normal;max-width:40em;color:#555}
tr.ok td.status{color:#186a18}
tr.flagged td.status{color:#a05a00}
tr.bad td.status{color:#b00020;font-weight:bold}
"""

# sorts the table by a column: numbers by value (empty cells last), text by its words
_SCRIPT = """
(function(){
var table=document.getElementById('models');var heads=table.tHead.rows[0].cells;
function key(cell,numeric){var v=cell.getAttribute('data-v');
 if(numeric){return v===''?NaN:parseFloat(v);}return v.toLowerCase();}
function sortBy(i){var head=heads[i];var up=head.getAttribute('aria-sort')!=='ascending';
 var numeric=head.getAttribute('data-type')==='number';var body=table.tBodies[0];
 var rows=Array.prototype.slice.call(body.rows);
 rows.sort(function(a,b){var x=key(a.cells[i],numeric),y=key(b.cells[i],numeric);
  if(numeric){if(isNaN(x)&&isNaN(y))return 0;if(isNaN(x))return 1;if(isNaN(y))return -1;}
  var c=x<y?-1:(x>y?1:0);return up?c:-c;});
 for(var j=0;j<heads.length;j++){heads[j].removeAttribute('aria-sort');}
 head.setAttribute('aria-sort',up?'ascending':'descending');
 rows.forEach(function(r){body.appendChild(r);});}
for(var i=0;i<heads.length;i++){(function(i){heads[i].addEventListener('click',function(){sortBy(i);});})(i);}
var m=/^#sort=(-?)(.+)$/.exec(location.hash);
if(m){var want=decodeURIComponent(m[2]);for(var k=0;k<heads.length;k++){if(heads[k].textContent===want){
 sortBy(k);if(m[1]==='-'){sortBy(k);}}}}
})();
"""


def _columns():
    """(key, label, type, formatter) of every column after the model's name."""
    from metrics.measures import PAPER

    cols = [("status", "status", "text", str), ("exit_code", "exit", "number", _plain),
            ("time_s", "time s", "number", lambda v: f"{v:.1f}")]
    cols += [(m.key, m.label, "number", m.format) for m in PAPER]
    cols += [("web_cross_sections", "web cross-sections", "number", None),
             ("quality_flag", "quality flag", "text", lambda v: "raised" if v else "no"),
             ("peak_rss_mb", "peak RSS MB", "number", lambda v: f"{v:.0f}"),
             ("worker", "worker", "text", str)]
    return cols


def _plain(value) -> str:
    return "" if value is None else str(value)


def _cell(value, kind: str, shown: str, css: str = "") -> str:
    sort_value = "" if value is None else (repr(float(value)) if kind == "number" else str(value))
    classes = " ".join(c for c in (css, "text" if kind == "text" else "") if c)
    cls = f' class="{classes}"' if classes else ""
    return f'<td{cls} data-v="{html.escape(sort_value)}">{html.escape(shown)}</td>'


def _row(model: dict, columns) -> str:
    status = model.get("status", "")
    css = status if status in GOOD else "bad"
    name = html.escape(model.get("model", ""))
    if status in GOOD:
        link = quote(model.get("model", "")) + "/" + MODEL_REPORT
        first = f'<td class="text" data-v="{name}"><a href="{html.escape(link)}">{name}</a></td>'
    else:
        first = f'<td class="text" data-v="{name}">{name}</td>'
    cells = [first]
    for key, _, kind, fmt in columns:
        if key == "web_cross_sections":
            exact, lines = model.get("web_exact"), model.get("web_lines")
            share = None if not lines or exact is None else exact / lines
            shown = "" if share is None else f"{exact}/{lines}"
            cells.append(_cell(share, kind, shown))
            continue
        value = model.get(key)
        if key == "quality_flag" and value is None:
            cells.append(_cell(None, kind, ""))
            continue
        shown = "" if value is None else fmt(value)
        cells.append(_cell(value, kind, shown, "status" if key == "status" else ""))
    message = model.get("message") or ("" if not model.get("folder_note") else model["folder_note"])
    cells.append(f'<td class="msg text" data-v="{html.escape(message)}">{html.escape(message)}</td>')
    return f'<tr class="{css}">' + "".join(cells) + "</tr>"


def render(summary: dict) -> str:
    """The page for one batch summary (the dict written as batch-summary.json)."""
    columns = _columns()
    heads = ['<th class="text" data-type="text">model</th>']
    heads += [f'<th class="{"text" if kind == "text" else ""}" data-type="{kind}">{html.escape(label)}</th>'
              for _, label, kind, _ in columns]
    heads.append('<th class="text" data-type="text">message</th>')
    rows = [_row(m, columns) for m in summary.get("models", [])]
    counts = ", ".join(f"{n} {s}" for s, n in summary.get("counts", {}).items() if n) or "no models"
    meta = [counts]
    if summary.get("resumed"):
        meta.append(f"{summary['resumed']} resumed from an earlier batch")
    meta.append(f"engine {summary.get('engine', 'local')}")
    meta.append(f"total {summary.get('total_time_s', 0):.1f} s")
    if summary.get("stopped_by"):
        meta.append(f"stopped by {summary['stopped_by']}")
    if summary.get("error"):
        meta.append(f"error: {summary['error']}")
    meta.append(f"exit code {summary.get('exit_code')}")
    meta.append(f"shipcad {summary.get('shipcad', '')}")
    title = "shipcad batch"
    return "\n".join([
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{title}</title>",
        f"<style>{_STYLE}</style></head><body>",
        f"<h1>{title}: {len(rows)} models</h1>",
        f'<p class="meta">{html.escape("; ".join(meta))}. Click a column head to sort; a model\'s name opens '
        f"its own report.</p>",
        '<table id="models"><thead><tr>' + "".join(heads) + "</tr></thead>",
        "<tbody>", *rows, "</tbody></table>",
        f"<script>{_SCRIPT}</script>",
        f'<script type="application/json" id="summary">{_json_for_script(summary)}</script>',
        "</body></html>", ""])


def _json_for_script(summary: dict) -> str:
    """The summary itself, for a reader's scripts; `<` escaped so no text can end the element."""
    return json.dumps(summary, sort_keys=False).replace("<", "\\u003c")


def write_batch_report(summary: dict, path: Path) -> Path:
    write_text(Path(path), render(summary))
    return Path(path)
