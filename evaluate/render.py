"""The report model and its three renderings: ``metrics.json``, ``report.md``, ``report.html``.

A :class:`Report` is sections of text, tables and figures. :func:`write_report` writes it
as ``metrics.json`` (every number, from ``Report.metrics``), ``report.md`` (markdown tables,
figures linked as ``figures/<id>.png``) and ``report.html`` (one self-contained page: CSS
inline, the same PNGs embedded as base64). Both documents come from the Jinja2 templates
below, filled from the same :class:`Report`, so they cannot disagree; the HTML template
autoescapes every value. The templates are module strings (not package data files) so an
installed clutterkit always has them.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jinja2
import numpy as np

from clutterkit.outdir import (
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    check_dir,
    claim_dir,
)

KIND = "evaluation"
"""The outdir kind of every folder ``clutterkit evaluate`` writes."""
LEGACY_FILE = "metrics.json"
"""What marks an evaluation folder written before outdir markers existed."""
REPORT_FILES = ("metrics.json", "report.md", "report.html", "figures")
"""The top-level names :func:`write_report` writes in an evaluation folder."""


@dataclass
class Table:
    """One table: ``rows`` of cells (str or number) under ``header``."""

    id: str
    caption: str
    header: list[str]
    rows: list[list[Any]]
    note: str = ""


@dataclass
class Figure:
    """One PNG figure (bytes) with a caption."""

    id: str
    caption: str
    png: bytes


@dataclass
class Section:
    """A titled part of a report: text, tables, figures and preformatted text, in that order."""

    title: str
    text: str = ""
    tables: list[Table] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    preformatted: str = ""


@dataclass
class Report:
    """Everything a report shows; ``metrics`` is written verbatim as ``metrics.json``."""

    title: str
    metrics: dict
    sections: list[Section] = field(default_factory=list)


def fmt(value: Any, digits: int = 4, percent: bool = False) -> str:
    """A table cell: ``-`` for None/NaN, ``x.xxxx`` for floats, ``xx.x`` with ``percent``."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)) and not percent:
        return str(int(value))
    if isinstance(value, (float, int, np.floating, np.integer)):
        return f"{100 * float(value):.{digits}f}" if percent else f"{float(value):.{digits}f}"
    return str(value)


MARKDOWN_TEMPLATE = """\
# {{ report.title }}
{% for section in report.sections %}
## {{ section.title }}
{% if section.text %}
{{ section.text }}
{% endif %}
{%- for table in section.tables %}
**{{ table.caption }}**

| {{ table.header | join(" | ") }} |
|{% for _ in table.header %}---|{% endfor %}
{% for row in table.rows -%}
| {{ row | join(" | ") }} |
{% endfor %}
{%- if table.note %}
*{{ table.note }}*
{% endif %}
{%- endfor %}
{%- for figure in section.figures %}
![{{ figure.caption }}](figures/{{ figure.id }}.png)

*{{ figure.caption }}*
{% endfor %}
{%- if section.preformatted %}
```
{{ section.preformatted | trim }}
```
{% endif %}
{%- endfor %}
"""
"""``report.md``: one ``##`` heading per section, markdown tables, figures as links."""

HTML_TEMPLATE = """\
<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>{{ report.title }}</title><style>{{ css }}</style></head><body>
<h1>{{ report.title }}</h1>
{% for section in report.sections -%}
<section><h2>{{ section.title }}</h2>
{% for paragraph in paragraphs(section.text) %}<p>{{ paragraph }}</p>
{% endfor -%}
{% for table in section.tables -%}
<table id="{{ table.id }}"><caption>{{ table.caption }}</caption>
<thead><tr>{% for h in table.header %}<th>{{ h }}</th>{% endfor %}</tr></thead><tbody>
{% for row in table.rows %}<tr>{% for cell in row %}<td>{{ cell }}</td>{% endfor %}</tr>
{% endfor %}</tbody></table>
{% if table.note %}<p class="note">{{ table.note }}</p>
{% endif %}
{%- endfor %}
{% for figure in section.figures -%}
<figure id="{{ figure.id }}"><img alt="{{ figure.caption }}" src="data:image/png;base64,\
{{ base64(figure.png) }}"><figcaption>{{ figure.caption }}</figcaption></figure>
{% endfor -%}
{% if section.preformatted %}<pre>{{ section.preformatted }}</pre>
{% endif -%}
</section>
{% endfor -%}
</body></html>
"""
"""``report.html``: one self-contained page (autoescaped, figures as base64 PNG)."""

CSS = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;
color:#222}table{border-collapse:collapse;margin:.5em 0 1.5em}th,td{border:1px solid #bbb;
padding:3px 8px;text-align:right}th{background:#eee}td:first-child,th:first-child{text-align:left}
caption{font-weight:bold;text-align:left;padding:4px 0}figure{margin:1em 0}
img{max-width:100%}figcaption{font-style:italic}pre{background:#f6f6f6;padding:8px;
overflow:auto}.note{font-size:90%;color:#555}"""

_MARKDOWN = jinja2.Environment(autoescape=False, keep_trailing_newline=True,
                               undefined=jinja2.StrictUndefined).from_string(MARKDOWN_TEMPLATE)
_HTML = jinja2.Environment(autoescape=True, keep_trailing_newline=True,
                           undefined=jinja2.StrictUndefined).from_string(HTML_TEMPLATE)


def render_markdown(report: Report) -> str:
    """``report.md`` of ``report`` (:data:`MARKDOWN_TEMPLATE`)."""
    return _MARKDOWN.render(report=report)


def render_html(report: Report) -> str:
    """``report.html`` of ``report`` (:data:`HTML_TEMPLATE`): CSS inline, figures base64."""
    return _HTML.render(
        report=report, css=CSS,
        paragraphs=lambda text: [p for p in text.split("\n\n") if p] if text else [],
        base64=lambda png: base64.b64encode(png).decode("ascii"))


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars as Python numbers, dict keys as str and NaN as None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def write_report(report: Report, out: Path) -> None:
    """Write ``metrics.json``, ``report.md``, ``report.html`` and ``figures/*.png`` to ``out``
    (a claimed folder), each atomically.

    ``metrics["report"]`` lists the ids of every table and figure, so a reader (or a test)
    can check the HTML holds them all.
    """
    out = Path(out)
    report.metrics["report"] = {
        "tables": [t.id for s in report.sections for t in s.tables],
        "figures": [f.id for s in report.sections for f in s.figures]}
    for section in report.sections:
        for figure in section.figures:
            atomic_write_bytes(out / "figures" / f"{figure.id}.png", figure.png)
    atomic_write_json(out / "metrics.json", jsonable(report.metrics))
    atomic_write_text(out / "report.md", render_markdown(report))
    atomic_write_text(out / "report.html", render_html(report))


def report_into(out: Path, inputs: list[Path], overwrite: bool,
                make_report: Callable[[], Report]) -> Report:
    """Every ``clutterkit evaluate`` command's sequence, and the experiment's evaluate stage:
    check ``out`` (nothing touched; an ``out`` that is or holds an input is refused), run
    ``make_report()``, then claim ``out`` (kind :data:`KIND`), :func:`write_report` into it
    and release the claim whatever happens. Returns the report."""
    claim_args = {"owned": REPORT_FILES, "overwrite": overwrite, "inputs": inputs,
                  "legacy": LEGACY_FILE}
    check_dir(out, KIND, **claim_args)
    report = make_report()
    claim = claim_dir(out, KIND, **claim_args)
    try:
        write_report(report, claim.path)
    finally:
        claim.release()
    return report
