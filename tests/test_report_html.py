"""Pieces of a self-contained page: embedded PNGs, escaping, numbers as a reader wants them."""
import base64
import math

import matplotlib

matplotlib.use("Agg")

from gcal.report.html import escape_html, new_figure, number_text, img_tag, html_page, png_bytes
from tests.conftest import PNG_MAGIC


def test_a_figure_becomes_an_embedded_png():
    fig = new_figure(3.0, 2.0)
    fig.add_subplot().plot([0, 1], [1, 0])
    png = png_bytes(fig)
    assert png.startswith(PNG_MAGIC)
    tag = img_tag(png, 'a "quoted" <alt>')
    assert tag.startswith('<img src="data:image/png;base64,') and 'alt="a &quot;quoted&quot; &lt;alt&gt;"' in tag
    data = tag.split("base64,")[1].split('"')[0]
    assert base64.b64decode(data) == png


def test_text_is_escaped_and_numbers_formatted():
    assert escape_html("<b>&") == "&lt;b&gt;&amp;"
    assert number_text(1234.5678) == "1.23e+03" and number_text(0.5) == "0.5" and number_text(2.0, 2) == "2"
    assert number_text(float("nan")) == "—" and number_text(None) == "—" and number_text(math.inf) == "∞"


def test_a_page_has_its_style_inline_and_its_title_escaped():
    page = html_page("a < b", "<p>body</p>")
    assert page.startswith("<!DOCTYPE html>") and "<title>a &lt; b</title>" in page
    assert "<style>" in page and "<p>body</p>" in page and "<link" not in page and "http" not in page
