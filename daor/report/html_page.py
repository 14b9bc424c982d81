"""`daor report`: one self-contained HTML page of an experiment directory."""

from __future__ import annotations

import base64
import html
import json
import re
from datetime import datetime, timezone
from pathlib import Path

from daor.common.atomic import can_write, check_can_write, write_bytes_atomic, write_text_atomic
from daor.evaluation.document import Cell, Document, Heading, Paragraph
from daor.evaluation.table import long_rows, table_document
from daor.experiments.directory import write_tables
from daor.report.experiment import Experiment
from daor.report.figures import Figure, Figures, build_figures
from daor.report.live_table import live_document

PAGE_NAME = "report.html"
FIGURE_DIR = "figures"
CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; color: #222;
       max-width: 1150px; margin: 2em auto; padding: 0 1.2em; line-height: 1.45; }
h1 { font-size: 1.7em; margin-bottom: 0.2em; } h2 { margin-top: 1.8em; border-bottom:
  1px solid #ddd; padding-bottom: 0.2em; } h3 { margin-top: 1.3em; } h4 { margin: 1em 0 0.4em; }
.sub { color: #666; margin-top: 0; }
table { border-collapse: collapse; margin: 0.5em 0 1em; font-size: 0.88em; }
th, td { border: 1px solid #d0d0d0; padding: 0.25em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; } th { background: #f3f3f3; }
table.manifest td { text-align: left; vertical-align: top; }
figure { margin: 1.2em 0 2.2em; } figure img { max-width: 100%; height: auto;
  border: 1px solid #eee; } figcaption { font-size: 0.92em; color: #333; margin-top: 0.4em; }
code { background: #f5f5f5; padding: 0 0.25em; } .notes li { color: #8a4b00; }
"""
INTRO = (
    "This page reports an experiment of <b>daor</b>, a re-implementation of Malmir et al., "
    "<i>Deep Active Object Recognition by Joint Label and Action Prediction</i> (CVIU 2016). "
    "A robot turns an object in its gripper; after each view a network fuses the view's label "
    "belief into a state (Naive Bayes, NB, or the Dirichlet belief update, DR; DN is the "
    "Dirichlet model that may not revisit a pose) and predicts the value of each of 10 "
    "rotations. The learned policy (DAOR) is compared with random actions (Rnd), sequential "
    "sweeps (Seq), information gain (InfoGain) and a label-aware Oracle. Below: the run's "
    "manifest, the analogue of the paper's Table 3, and the figures of its Section 5."
)
LIVE_INTRO = (
    "Runs evaluated with <code>daor evaluate RUN --live</code> played new episodes in the "
    "simulator their store came from, each view rendered at the exact angle the policy "
    "turned to, over the recorded joint range. Beside them, the same runs on the recorded "
    "test tracks, where a turn reads the nearest recorded frame; the last row of each "
    "policy is the paired difference (mean ± 95% CI over the runs that have both)."
)


def _inline(text: str) -> str:
    """Escape text and render its `code` spans."""
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", html.escape(text.strip(), quote=False))


def _cell_html(cell: Cell, tag: str = "td") -> str:
    text = _inline(cell.text)
    return f"<{tag}>{f'<strong>{text}</strong>' if cell.bold else text}</{tag}>"


def document_html(document: Document, top: int = 3) -> str:
    """A results document as HTML: headings (level 1 → h`top`), paragraphs and tables."""
    out: list[str] = []
    for block in document:
        if isinstance(block, Heading):
            level = min(block.level + top - 1, 6)
            out.append(f"<h{level}>{_inline(block.text)}</h{level}>")
        elif isinstance(block, Paragraph):
            out.append(f"<p>{_inline(block.text)}</p>")
        else:
            rows = ["<tr>" + "".join(f"<th>{_inline(h)}</th>" for h in block.header) + "</tr>"]
            rows += ["<tr>" + "".join(_cell_html(c) for c in row) + "</tr>" for row in block.rows]
            out.append("<table>\n" + "\n".join(rows) + "\n</table>")
    return "\n".join(out)


def manifest_html(exp: Experiment) -> str:
    """The experiment manifest as a two-column table."""
    m = exp.manifest
    rows: list[tuple[str, str]] = [("directory", str(exp.path.resolve()))]
    for key in ("data", "preset", "seeds", "arms", "variants", "policies"):
        if key in m:
            value = m[key]
            rows.append((key, ", ".join(map(str, value)) if isinstance(value, list)
                         else str(value)))
    if m.get("overrides"):
        rows.append(("overrides", json.dumps(m["overrides"], sort_keys=True)))
    names = [r.name for r in exp.runs]
    planned = m.get("runs") or names
    rows.append(("runs", f"{len(names)} of {len(planned)} planned found, "
                 f"{len(exp.summaries)} with results: " + ", ".join(names or ["none"])))
    if not m:
        rows.append(("note", "no experiment.json: results read from the files found"))
    body = "\n".join(f"<tr><td><b>{html.escape(k)}</b></td><td>{html.escape(v)}</td></tr>"
                     for k, v in rows)
    return f'<table class="manifest">\n{body}\n</table>'


def figure_html(fig: Figure) -> str:
    data = base64.b64encode(fig.png).decode("ascii")
    return (f'<figure id="{fig.name}">\n<h3>{html.escape(fig.title)}</h3>\n'
            f'<img alt="{html.escape(fig.title)}" src="data:image/png;base64,{data}">\n'
            f"<figcaption><b>{html.escape(fig.name)}.</b> {html.escape(fig.caption)}"
            "</figcaption>\n</figure>")


def render_page(exp: Experiment, table: Document, figures: Figures) -> str:
    """The whole page as one HTML string, with every figure inlined as base64 PNG."""
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in [*exp.missing, *figures.notes])
    contents = "".join(f'<li><a href="#{f.name}">{html.escape(f.title)}</a></li>'
                       for f in figures.items)
    parts = [
        "<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
        f"<title>daor report: {html.escape(exp.path.resolve().name)}</title>",
        f"<style>{CSS}</style>", "</head>", "<body>",
        "<h1>Deep active object recognition: experiment report</h1>",
        f'<p class="sub">{html.escape(str(exp.path.resolve()))}, written {stamp} by '
        "<code>daor report</code></p>",
        f"<p>{INTRO}</p>",
        "<h2>Experiment</h2>", manifest_html(exp),
        "<h2>Accuracy after 0-5 actions (Table 3)</h2>", document_html(table),
    ]
    live = live_document(exp)
    if live:
        parts += ["<h2>Recorded tracks and the live simulator (closed loop)</h2>",
                  f"<p>{LIVE_INTRO}</p>", document_html(live)]
    parts += [
        "<h2>Figures</h2>", f"<ul>{contents}</ul>",
        *(figure_html(f) for f in figures.items),
    ]
    if notes:
        parts += ["<h2>Notes</h2>", f'<ul class="notes">{notes}</ul>']
    parts += ["</body>", "</html>"]
    return "\n".join(parts) + "\n"


def _title(exp: Experiment) -> str:
    data = exp.manifest.get("data")
    name = Path(data).name if data else exp.path.resolve().name
    return f"daor reproduce: {name}, preset {exp.manifest.get('preset', '?')}"


def write_report(directory: str | Path, out: str | Path | None = None) -> Path:
    """Rewrite DIR/table.md (and results.csv), save DIR/figures/*.png and write the
    self-contained page (default DIR/report.html), all atomically; return the page's path.

    Where DIR cannot be written (another's experiment on a read-only share), the page goes to
    `out` alone, which must then be given, and DIR is left as it is."""
    exp = Experiment.load(directory)
    if out is None:
        check_can_write(exp.path, "pass --out PAGE to write the report elsewhere")
    in_place = out is None or can_write(exp.path)
    if in_place:
        write_tables(exp.path, exp.summaries, _title(exp))
    table = table_document(long_rows(exp.summaries), _title(exp))
    figures = build_figures(exp)
    for fig in figures.items if in_place else ():
        write_bytes_atomic(exp.path / FIGURE_DIR / f"{fig.name}.png", fig.png)
    page = Path(out) if out is not None else exp.path / PAGE_NAME
    write_text_atomic(page, render_page(exp, table, figures))
    return page
