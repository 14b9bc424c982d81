"""`daor report`: one self-contained HTML page of an experiment directory."""

from __future__ import annotations

import base64
import html
import json
import re
from datetime import datetime, timezone
from pathlib import Path

from daor.atomic import write_bytes_atomic, write_text_atomic
from daor.experiments.table import write_tables
from daor.report.experiment import Experiment
from daor.report.figures import Figure, Figures, build_figures
from daor.report.live_table import live_table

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
    """Escape a Markdown cell or line and render **bold** and `code`."""
    out = html.escape(text.strip(), quote=False)
    out = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", out)
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", out)


def _cells(line: str) -> list[str]:
    return [c for c in line.strip().strip("|").split("|")]


def _table(lines: list[str]) -> str:
    head, body = _cells(lines[0]), lines[1:]
    if body and re.fullmatch(r"\|?\s*:?-{1,}:?\s*(\|\s*:?-{1,}:?\s*)*\|?", body[0].strip()):
        body = body[1:]
    rows = ["<tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head) + "</tr>"]
    rows += ["<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in _cells(r)) + "</tr>"
             for r in body]
    return "<table>\n" + "\n".join(rows) + "\n</table>"


def markdown_to_html(md: str, top: int = 3) -> str:
    """The subset of Markdown that table.md uses: headings (# → h`top`), pipe tables,
    paragraphs, **bold** and `code`."""
    out: list[str] = []
    lines = md.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].rstrip()
        if line.lstrip().startswith("|"):
            j = i
            while j < len(lines) and lines[j].lstrip().startswith("|"):
                j += 1
            out.append(_table(lines[i:j]))
            i = j
            continue
        heading = re.match(r"^(#{1,6})\s+(.*)$", line)
        if heading:
            level = min(len(heading[1]) + top - 1, 6)
            out.append(f"<h{level}>{_inline(heading[2])}</h{level}>")
        elif line.strip():
            out.append(f"<p>{_inline(line)}</p>")
        i += 1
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


def render_page(exp: Experiment, table_md: str, figures: Figures) -> str:
    """The whole page as one HTML string, with every figure inlined as base64 PNG."""
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in figures.notes)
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
        "<h2>Accuracy after 0-5 actions (Table 3)</h2>", markdown_to_html(table_md),
    ]
    live_md = live_table(exp)
    if live_md:
        parts += ["<h2>Recorded tracks and the live simulator (closed loop)</h2>",
                  f"<p>{LIVE_INTRO}</p>", markdown_to_html(live_md)]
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
    self-contained page (default DIR/report.html), all atomically; return the page's path."""
    exp = Experiment.load(directory)
    table_md = write_tables(exp.path, exp.summaries, _title(exp))
    figures = build_figures(exp)
    for fig in figures.items:
        write_bytes_atomic(exp.path / FIGURE_DIR / f"{fig.name}.png", fig.png)
    page = Path(out) if out is not None else exp.path / PAGE_NAME
    write_text_atomic(page, render_page(exp, table_md, figures))
    return page
