"""The HTML pieces the report page is made of: escaping, number formats, tables, figures.

Nothing here knows about a diagnosis: cells arrive as text or HTML, figures as matplotlib
figures or PNG bytes, and come back as HTML strings for ``fitting._report`` to lay out.
"""

import base64
import html
import io

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg

from fitting._plots import DPI


def esc(value):
    return html.escape(str(value))


def fmt(value, spec=".4g"):
    if value is None:
        return "–"
    value = float(value)
    if not np.isfinite(value):
        return "–"
    return format(value, spec)


def p_sentence(value):
    """'p = 0.21' or 'p &lt; 1e-300', for a sentence."""
    text = p_text(value)
    return f"p {text}" if text.startswith("&lt;") else f"p = {text}"


def p_text(value):
    if value is None:
        return "–"
    # chi-square tail probabilities underflow to 0 below ~1e-300
    return "&lt; 1e-300" if value == 0 else fmt(value, ".2g")


CSS = """
body { font-family: system-ui, sans-serif; max-width: 1320px; margin: 1.5em auto; color: #222;
       line-height: 1.4; padding: 0 1em; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
h3 { margin-bottom: 0.2em; }
.verdict { font-size: 1.35em; font-weight: 600; border-left: 6px solid #1f77b4;
           background: #eef4fa; padding: 0.7em 1em; }
.verdict.none { border-color: #888; background: #f2f2f2; }
dl.provenance { display: grid; grid-template-columns: max-content auto; gap: 0.1em 1.2em;
                font-size: 0.9em; color: #333; margin: 0.4em 0 1em; }
dl.provenance dt { font-weight: 600; } dl.provenance dd { margin: 0; word-break: break-all; }
table { border-collapse: collapse; margin: 0.6em 0 1.2em; font-size: 0.9em; }
th, td { border-bottom: 1px solid #ddd; padding: 0.22em 0.7em; text-align: right; }
th { background: #f5f5f5; } td.l, th.l { text-align: left; }
td { font-variant-numeric: tabular-nums; }
tr.selected td { font-weight: 600; background: #eef4fa; }
tr.screened td { color: #888; }
td.moved { font-weight: 600; color: #b3541e; }
td.strong { font-weight: 600; color: #b3541e; }
img { max-width: 100%; } figure { margin: 1em 0; }
figcaption { color: #555; font-size: 0.9em; }
.meta, .note { color: #444; }
details summary { cursor: pointer; color: #333; }
.columns { display: flex; flex-wrap: wrap; gap: 0 2.5em; align-items: flex-start; }
"""


def table(header, rows, left=1, row_classes=None):
    """An HTML table; the first ``left`` columns are left-aligned; cells are HTML already."""
    out = ["<table>", "<tr>"]
    out += [
        f'<th class="l">{h}</th>' if i < left else f"<th>{h}</th>" for i, h in enumerate(header)
    ]
    out.append("</tr>")
    for k, row in enumerate(rows):
        cls = f' class="{row_classes[k]}"' if row_classes and row_classes[k] else ""
        out.append(f"<tr{cls}>")
        for i, cell in enumerate(row):
            if isinstance(cell, tuple):  # (html, css class)
                cell, extra = cell
            else:
                extra = ""
            classes = " ".join(c for c in ("l" if i < left else "", extra) if c)
            out.append(f'<td class="{classes}">{cell}</td>' if classes else f"<td>{cell}</td>")
        out.append("</tr>")
    out.append("</table>")
    return "\n".join(out)


def figure(data, alt, caption):
    encoded = base64.b64encode(data).decode("ascii")
    return (
        f'<figure><img src="data:image/png;base64,{encoded}" alt="{esc(alt)}">'
        f"<figcaption>{caption}</figcaption></figure>"
    )


def png(fig):
    """The figure as PNG bytes at DPI.

    Drawn once, by the Agg canvas itself: ``savefig`` draws a figure with a layout engine
    twice (once without rendering, to lay it out, then again), ~10 % of a report; the
    pixels are the same, and no ``savefig.*`` setting of the user's matplotlibrc enters.
    The figure keeps its own dpi and canvas.
    """
    buffer = io.BytesIO()
    dpi, canvas = fig.dpi, fig.canvas
    fig.set_dpi(DPI)
    try:
        FigureCanvasAgg(fig).print_png(buffer)
    finally:
        fig.set_dpi(dpi)
        fig.set_canvas(canvas)
    return buffer.getvalue()


def section(sid, title, *content):
    return f'<section id="{sid}">\n<h2>{title}</h2>\n' + "\n".join(content) + "\n</section>"
