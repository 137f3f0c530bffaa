"""Pieces of a self-contained HTML page: the style, figures embedded as base64 PNG ``data:`` URIs, escaping.

The figures are ``matplotlib.figure.Figure`` objects (no pyplot, no screen needed).
"""
import base64
import html
import io
import math

from matplotlib.figure import Figure

DPI = 110


def new_figure(width: float, height: float, **kw) -> Figure:
    return Figure(figsize=(width, height), layout="constrained", **kw)


def png_bytes(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def img_tag(png: bytes, alt: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{html.escape(alt)}">'


def escape_html(x) -> str:
    return html.escape(str(x))


def number_text(x: float, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    if isinstance(x, float) and math.isinf(x):
        return "∞"
    return f"{x:.{digits}g}"


_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; vertical-align: top; }
th { background: #f2f2f2; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
td.ok { color: #1a7f37; } td.bad { color: #c62828; font-weight: bold; }
img { max-width: 100%; display: block; margin: 0.5em 0 1.5em; }
details summary { cursor: pointer; }
.note { color: #555; font-size: 0.9em; }
.verdict { border: 2px solid #888; border-radius: 6px; padding: 0.3em 1em; margin: 1em 0; background: #fafafa; }
.verdict .ok, span.ok { color: #1a7f37; } .verdict .bad, span.bad { color: #c62828; font-weight: bold; }
"""


def html_page(title: str, body: str) -> str:
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n<title>{escape_html(title)}</title>\n'
            f"<style>{_STYLE}</style>\n</head>\n<body>\n{body}\n</body>\n</html>\n")
