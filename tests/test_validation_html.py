"""The HTML report machinery: self-contained, loads in headless Chromium with every image decoded."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from chromium_page import chromium, load_page  # noqa: E402
from hdtsim.validation.html import HtmlReport  # noqa: E402


def _report():
    rep = HtmlReport("test report", "constructed")
    rep.heading("A table")
    rep.table(["name", "value"], [["a", 1.23456], ["b", float("nan")], ["c", True]])
    for k in range(2):
        fig, ax = plt.subplots(figsize=(3, 2))
        ax.plot(np.arange(10) * k)
        rep.figure(fig, f"figure {k}", name=f"f{k}")
    return rep


def test_report_is_self_contained(tmp_path):
    text = _report().render()
    assert "data:image/png;base64," in text
    assert "http://" not in text and "https://" not in text and "src=\"/" not in text


@pytest.mark.skipif(chromium() is None, reason="chromium not installed (.ci/run installs it)")
def test_report_loads_in_chromium(tmp_path):
    p = tmp_path / "r.html"
    p.write_text(_report().render())
    out = load_page(p)
    assert out["attrs"].get("data-images-total") == "2"
    assert out["attrs"].get("data-images-ok") == "2"
    assert out["attrs"].get("data-errors", "") == ""
    assert out["console_errors"] == []
    # and the check can fail: a broken image and a script error are seen
    bad = tmp_path / "bad.html"
    bad.write_text(_report().render().replace("</body>", '<img src="data:image/png;base64,AAAA">'
                                              "<script>undefinedFunction()</script></body>"))
    out = load_page(bad)
    assert out["attrs"].get("data-images-ok") == "2" and out["attrs"].get("data-images-total") == "3"
    assert "undefinedFunction" in out["attrs"].get("data-errors", "")
