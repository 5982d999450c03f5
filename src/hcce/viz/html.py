"""Small HTML building blocks of the report: escaped text, tables, embedded figures, notes.

Everything is inline (one file, no network): figures are PNGs in ``data:`` URIs, the style
sheet is in the page, and there is no script.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Iterable, Sequence
from typing import Any

STYLE = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.5em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.8em; }
h3 { font-size: 1.05em; margin-bottom: 0.3em; }
table { border-collapse: collapse; margin: 0.4em 0 1em; font-size: 0.88em; }
td, th { border: 1px solid #ddd; padding: 2px 8px; text-align: left; vertical-align: top; }
th { background: #f2f2f2; }
img.figure { display: block; max-width: 100%; margin: 0.4em 0 1em; }
.note { background: #fff6d9; border-left: 4px solid #e0b000; padding: 0.4em 0.8em; }
ul.tree, ul.tree ul { list-style: none; padding-left: 1.4em; }
ul.tree li { margin: 0.2em 0; }
.badge { border-radius: 3px; padding: 0 5px; font-size: 0.82em; color: #fff; }
.frozen { background: #2c6fb5; } .seeded { background: #3a9a4a; } .new { background: #888; }
.kind { color: #666; font-size: 0.85em; }
"""


def esc(value: object) -> str:
    return html.escape(str(value), quote=True)


def fmt(value: object, digits: int = 4) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        if value != value:
            return "—"
        return f"{value:.{digits}g}"
    return str(value)


def table(header: Sequence[str], rows: Iterable[Sequence[object]], cls: str = "") -> str:
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    body = "".join(
        "<tr>" + "".join(f"<td>{esc(fmt(c))}</td>" for c in row) + "</tr>" for row in rows
    )
    attr = f' class="{esc(cls)}"' if cls else ""
    return f"<table{attr}><tr>{head}</tr>{body}</table>"


def facts(pairs: Iterable[tuple[str, object]]) -> str:
    rows = "".join(f"<tr><th>{esc(k)}</th><td>{esc(fmt(v))}</td></tr>" for k, v in pairs)
    return f'<table class="facts">{rows}</table>'


def note(text: str) -> str:
    return f'<p class="note">{esc(text)}</p>'


def png_data_uri(fig: Any, dpi: int = 90) -> str:
    """A matplotlib ``Figure`` as a ``data:image/png;base64,...`` URI (Agg canvas, no pyplot)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def figure(fig: Any, alt: str, dpi: int = 90) -> str:
    return f'<img class="figure" alt="{esc(alt)}" src="{png_data_uri(fig, dpi)}">'


def page(title: str, body: str) -> str:
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{esc(title)}</title><style>{STYLE}</style></head>"
        f"<body>\n{body}\n</body></html>\n"
    )
