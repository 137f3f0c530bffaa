"""Pieces of a self-contained page: embedded PNGs, escaping, numbers as a reader wants them."""
import base64
import math

import matplotlib

matplotlib.use("Agg")

from gcal.report.html import _esc, _figure, _fmt, _img, _page, _png
from tests.conftest import PNG_MAGIC


def test_a_figure_becomes_an_embedded_png():
    fig = _figure(3.0, 2.0)
    fig.add_subplot().plot([0, 1], [1, 0])
    png = _png(fig)
    assert png.startswith(PNG_MAGIC)
    tag = _img(png, 'a "quoted" <alt>')
    assert tag.startswith('<img src="data:image/png;base64,') and 'alt="a &quot;quoted&quot; &lt;alt&gt;"' in tag
    data = tag.split("base64,")[1].split('"')[0]
    assert base64.b64decode(data) == png


def test_text_is_escaped_and_numbers_formatted():
    assert _esc("<b>&") == "&lt;b&gt;&amp;"
    assert _fmt(1234.5678) == "1.23e+03" and _fmt(0.5) == "0.5" and _fmt(2.0, 2) == "2"
    assert _fmt(float("nan")) == "—" and _fmt(None) == "—" and _fmt(math.inf) == "∞"


def test_a_page_has_its_style_inline_and_its_title_escaped():
    page = _page("a < b", "<p>body</p>")
    assert page.startswith("<!DOCTYPE html>") and "<title>a &lt; b</title>" in page
    assert "<style>" in page and "<p>body</p>" in page and "<link" not in page and "http" not in page
