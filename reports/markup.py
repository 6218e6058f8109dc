"""HTML building blocks of the report pages: cells, tables, figures, notes and the page shell.

Numbers in tables are the DataFrame values written with :func:`format_value` (integers exactly,
floats to 7 significant digits), so a reader (or a test) can parse a table back and compare it to
the frame it came from.
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Callable, Mapping

import numpy as np
import pandas as pd

__all__ = [
    "CSS",
    "FEATURE_DIGITS",
    "esc",
    "figure",
    "format_value",
    "frame_to_html",
    "note",
    "page",
    "scroll",
]

FEATURE_DIGITS = 7  # significant digits of floats in tables
WRAP_CHARS = 24  # text cells longer than this may wrap after _ - . / (a <wbr>: the text stays the same)
_BREAKS = re.compile(r"([_./-])")

CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 1.5em;
       color: #222; max-width: 1400px; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
h3 { font-size: 1.0em; margin-top: 1.2em; }
table { border-collapse: collapse; font-size: 0.78em; margin: 0.4em 0 1em 0; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
th { background: #f0f0f0; } td.text, th.text { text-align: left; }
tr:nth-child(even) td { background: #fafafa; }
.note { color: #555; font-size: 0.85em; } .warn { color: #a33; }
figure { display: inline-block; margin: 0.3em; vertical-align: top; }
figcaption { font-size: 0.75em; color: #555; max-width: 460px; }
img { max-width: 100%; }
nav a { margin-right: 1em; }
.scroll { overflow-x: auto; max-width: 100%; }
figure.wide figcaption { max-width: none; }
ul.listing { font-size: 0.8em; color: #444; margin: 0.2em 0 0.8em 0; }
"""


def format_value(value: object) -> str:
    """A table cell: integers exactly, floats to 7 significant digits, NaN as ``NaN``."""
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return "True" if value else "False"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if math.isnan(v):
            return "NaN"
        return f"{v:.{FEATURE_DIGITS}g}"
    if value is pd.NA or value is pd.NaT:
        return ""
    return str(value)


def esc(text: object) -> str:
    """``text`` escaped for HTML text and attribute values."""
    return html.escape(str(text), quote=True)


def _wrappable(text: object, longer_than: int, escaped: bool = False) -> str:
    """``text`` escaped, with a line-break opportunity (``<wbr>``, invisible to a parser of the
    text) after each ``_ - . /`` when it is longer than ``longer_than`` characters."""
    out = str(text) if escaped else esc(text)
    return _BREAKS.sub(r"\1<wbr>", out) if len(out) > longer_than else out


def frame_to_html(
    frame: pd.DataFrame,
    css_class: str = "",
    links: Mapping[str, Callable[[object], str | None]] | None = None,
    attrs: str = "",
) -> str:
    """An HTML table of every row and column of ``frame`` (header = column names); a missing
    value of a text column is an empty cell; a long text may wrap after ``_ - . /``.

    Args:
        frame: the table; cells are written with :func:`format_value` and escaped.
        css_class: class attribute of the ``<table>``.
        links: ``{column: value -> href or None}``: cells of these columns become links.
        attrs: further attributes of the ``<table>`` element (already escaped).
    """
    links = links or {}
    numeric = {c for c in frame.columns if pd.api.types.is_numeric_dtype(frame[c].dtype)}
    head = "".join(
        f'<th class="{"num" if c in numeric else "text"}">{_wrappable(c, 12)}</th>' for c in frame.columns
    )
    rows = []
    for values in frame.itertuples(index=False, name=None):
        cells = []
        for column, value in zip(frame.columns, values, strict=True):
            missing_text = column not in numeric and isinstance(value, float) and math.isnan(value)
            text = "" if missing_text else esc(format_value(value))
            if column not in numeric:
                text = _wrappable(text, WRAP_CHARS, escaped=True)
            href = links[column](value) if column in links else None
            if href:
                text = f'<a href="{esc(href)}">{text}</a>'
            cells.append(f'<td class="{"num" if column in numeric else "text"}">{text}</td>')
        rows.append("<tr>" + "".join(cells) + "</tr>")
    cls = f' class="{esc(css_class)}"' if css_class else ""
    extra = f" {attrs}" if attrs else ""
    return f"<table{cls}{extra}><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"


def figure(uri: str, caption: str = "", css_class: str = "") -> str:
    """A ``<figure>`` of an image data URI with its caption (``css_class``: e.g. ``wide``, whose
    caption spans the figure)."""
    cap = f"<figcaption>{esc(caption)}</figcaption>" if caption else ""
    cls = f' class="{esc(css_class)}"' if css_class else ""
    return f'<figure{cls}><img src="{uri}" alt="{esc(caption or "plot")}">{cap}</figure>'


def scroll(inner: str) -> str:
    """``inner`` (a wide table) in a box that scrolls sideways instead of widening the page."""
    return f'<div class="scroll">{inner}</div>'


def note(text: str, warn: bool = False) -> str:
    """A note paragraph (``warn``: in red)."""
    return f'<p class="note{" warn" if warn else ""}">{esc(text)}</p>'


def page(title: str, body: str) -> str:
    """A complete self-contained HTML page (inline CSS, no scripts)."""
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{esc(title)}</title><style>{CSS}</style></head>\n<body>\n{body}\n</body></html>\n"
    )
