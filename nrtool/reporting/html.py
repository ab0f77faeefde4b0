"""The ``index.html`` page of ``nrtool report paper``: one self-contained static page.

No network: the CSS is inline and the figures are PNG files next to the page, referenced by
relative name. A tiny inline script sets, once the page has loaded,
``document.body.dataset.imagesLoaded = "N/M"`` (N of the M images decoded, i.e. with
``naturalWidth > 0``), so a headless browser's ``--dump-dom`` shows whether every figure
loaded (``data-images-loaded="M/M"``).

Layout: title and reporting environment, a contents list with each table's status and run
count, the honest-protocol text, the verdict legend, then per table its provenance, the table
(paper cells coloured by verdict), its notes and its figures; the report's warnings last.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from html import escape
from typing import Any

from nrtool.reporting.paper_display import DisplayTable, provenance_lines
from nrtool.reporting.paper_model import HONEST_PROTOCOL, VERDICTS, PaperReport

__all__ = ["VERDICT_CLASSES", "render_page"]

#: CSS class of each verdict.
VERDICT_CLASSES: dict[str, str] = {
    "paper inside CI": "v-inside",
    "nrtool higher": "v-higher",
    "nrtool lower": "v-lower",
    "no paper value": "v-none",
    "no nrtool value": "v-none",
}

_CSS = """
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; margin: 0 auto;
       max-width: 1400px; padding: 0 1.5em 3em; color: #1d1d1d; background: #fff; }
h1 { margin: 0.8em 0 0.2em; } h2 { margin-top: 2em; border-bottom: 2px solid #ddd; }
.meta, .prov { color: #555; font-size: 12px; }
.prov { background: #f6f6f6; border-left: 3px solid #bbb; padding: 0.4em 0.8em; }
.prov li { margin: 0.1em 0; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 12px; }
th, td { border: 1px solid #d0d0d0; padding: 3px 6px; text-align: right; white-space: nowrap; }
th { background: #eee; position: sticky; top: 0; }
td:nth-child(1), td:nth-child(2), th:nth-child(1), th:nth-child(2) { text-align: left; }
.tablewrap { overflow-x: auto; }
.v-inside { background: #d9f2d9; } .v-higher { background: #fde4c8; }
.v-lower { background: #d6e6f7; } .v-none { color: #777; }
.legend span { padding: 1px 6px; margin-right: 0.6em; border: 1px solid #ccc; }
.status-ok { color: #1a7f37; font-weight: 600; } .status-not { color: #a40e26; font-weight: 600; }
.protocol { background: #fff8e1; border: 1px solid #f0d890; padding: 0.6em 1em; }
figure { display: inline-block; margin: 0.6em 1em 0.6em 0; vertical-align: top; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 12px; color: #444; max-width: 640px; }
.notes { font-size: 12px; color: #444; }
.warnings li { color: #8a4b00; }
"""

_SCRIPT = """
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (im) { return im.complete && im.naturalWidth > 0; }).length;
  document.body.dataset.imagesLoaded = ok + "/" + imgs.length;
});
"""


def _e(text: Any) -> str:
    return escape(str(text), quote=True)


def _table_html(t: DisplayTable) -> list[str]:
    out = ['<div class="tablewrap"><table>', "<thead><tr>"]
    out += [f"<th>{_e(h)}</th>" for h in t.headers]
    out.append("</tr></thead><tbody>")
    for row in t.rows:
        cells = []
        for c in row:
            cls = VERDICT_CLASSES.get(c.verdict or "", "")
            attr = f' class="{cls}" title="{_e(c.verdict)}"' if cls else ""
            cells.append(f"<td{attr}>{_e(c.text)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table></div>")
    return out


def render_page(
    report: PaperReport,
    tables: Sequence[DisplayTable],
    figures: Mapping[str, Sequence[tuple[str, str]]],
    *,
    tune: Sequence[tuple[str, str]] = (),
) -> str:
    """The HTML text of the page.

    Args:
        report: the report (manifest, warnings).
        tables: every table in display form (:func:`nrtool.reporting.paper_display.display_tables`).
        figures: per table id, the ``(file name, caption)`` of each figure written.
        tune: ``(link, summary)`` of each ``nrtool tune`` study among the inputs.
    """
    man = report.manifest
    git = man.get("git") or {}
    commit = git.get("commit", "unknown") if isinstance(git, Mapping) else "unknown"
    dirty = " (dirty)" if isinstance(git, Mapping) and git.get("dirty") else ""
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        "<title>nrtool vs the paper</title>",
        f"<style>{_CSS}</style>",
        f"<script>{_SCRIPT}</script>",
        "</head><body>",
        "<h1>nrtool vs the paper</h1>",
        '<p class="meta">A Neuromorphic Approach to Obstacle Avoidance in Robot Manipulation: '
        f"the paper's tables re-run with nrtool. Report made {_e(man.get('created_at'))} by "
        f"nrtool {_e(man.get('nrtool_version'))}, git {_e(commit)}{_e(dirty)}.</p>",
        "<h2>Contents</h2><ul>",
    ]
    for t in tables:
        meta = man["tables"][t.id]
        status = (
            f'<span class="status-ok">{meta["runs"]} runs</span>'
            if t.status == "ok"
            else '<span class="status-not">not run</span>'
        )
        out.append(f'<li><a href="#{_e(t.id)}">{_e(t.title)}</a> ({_e(t.id)}): {status}</li>')
    out.append("</ul>")
    out += [
        '<h2 id="honest-protocol">Honest protocol</h2>',
        f'<p class="protocol">{_e(HONEST_PROTOCOL)}</p>',
        '<p class="legend">Verdict of each paper cell: '
        + "".join(f'<span class="{VERDICT_CLASSES[v]}">{_e(v)}</span>' for v in VERDICTS[:4])
        + "</p>",
        '<p class="notes">"paper inside CI": the paper\'s value lies inside nrtool\'s 95 % '
        'interval (widened by the paper\'s rounding); "nrtool higher/lower": the whole '
        "interval lies above/below it. Rates: Wilson interval; means: percentile bootstrap.</p>",
    ]
    for t in tables:
        out.append(f'<section id="{_e(t.id)}"><h2>{_e(t.title)}</h2>')
        if t.status != "ok":
            out.append(
                '<p class="status-not">not run: no runs of recipe '
                f"paper-{_e(t.id)} were given.</p></section>"
            )
            continue
        out.append('<ul class="prov">')
        out += [f"<li>{_e(line)}</li>" for line in provenance_lines(report, t.id)]
        out.append("</ul>")
        out += _table_html(t)
        out += [f'<p class="notes">{_e(n)}</p>' for n in t.notes]
        for name, caption in figures.get(t.id, ()):
            out.append(
                f'<figure><img src="{_e(name)}" alt="{_e(caption)}">'
                f"<figcaption>{_e(caption)}</figcaption></figure>"
            )
        out.append("</section>")
    if tune:
        out.append('<h2 id="tune">Automated tuning (nrtool tune)</h2><ul class="prov">')
        out += [f'<li><a href="{_e(href)}">{_e(text)}</a></li>' for href, text in tune]
        out.append("</ul>")
    if report.warnings:
        out.append('<h2 id="warnings">Warnings</h2><ul class="warnings">')
        out += [f"<li>{_e(w)}</li>" for w in report.warnings]
        out.append("</ul>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"
