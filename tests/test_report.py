"""The HTML report, opened in a real headless browser, and the GIF of a saved FCS."""
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from fqjax.cli import main

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None and os.environ.get("FQJAX_REQUIRE_BROWSER") == "1":   # CI: must run
    raise RuntimeError("FQJAX_REQUIRE_BROWSER=1 but no chromium on PATH")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def browse(tmp_path, page, *extra, budget=30000):
    """Runs Chromium on ``page`` with virtual time (the animation plays to its end)."""
    out = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'chromium'}",
                          f"--virtual-time-budget={budget}", *extra, f"file://{page}#autoplay"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def attrs(dom, tag):
    head = re.search(rf"<{tag}\b([^>]*)>", dom).group(1)
    return dict(re.findall(r'([\w-]+)="([^"]*)"', head))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert main(["train", "--selection", "optimistic", "--learners", "48", "--blocks", "8",
                 "--out", str(out), "--report"]) == 0
    return out


@pytest.mark.skipif(CHROMIUM is None, reason="needs Chromium (.ci/run installs it)")
def test_report_plays_in_a_browser(run_dir, tmp_path):
    page = run_dir / "report.html"
    text = page.read_text()
    assert "http://" not in text.replace("http://www.w3.org/2000/svg", "")   # nothing fetched
    assert "https://" not in text
    dom = browse(tmp_path, page, "--dump-dom")
    html, body = attrs(dom, "html"), attrs(dom, "body")
    assert html["data-errors"] == "0", "the page logged an error"
    assert body["data-ready"] == "1" and body["data-finished"] == "success"
    # The robot moved from test pose A (50, 110) and its path ends at the ball (d < 20 cm).
    x, y = float(body["data-robot-x"]), float(body["data-robot-y"])
    assert np.hypot(x - 50.0, y - 110.0) > 40.0
    assert float(body["data-ball-distance"]) < 20.0
    assert int(body["data-step"]) >= 5
    assert 'id="rule-table"' in dom and dom.count("<tr") >= 28       # 27 rules + header
    assert 'id="curve-svg"' in dom and 'id="policy-svg"' in dom and 'id="robot"' in dom
    shot = tmp_path / "shot.png"
    browse(tmp_path, page, "--window-size=1300,1400", f"--screenshot={shot}", budget=3000)
    import matplotlib.image
    img = matplotlib.image.imread(shot)
    assert img.shape[0] >= 1000 and img.std() > 0.05       # a drawn page, not a blank one


@pytest.mark.skipif(CHROMIUM is None, reason="needs Chromium (.ci/run installs it)")
def test_seed_study_report_shows_every_configuration(tmp_path):
    out = tmp_path / "study"
    assert main(["seeds", "--learners", "12", "--chunk", "12", "--set", "blocks=3",
                 "--vs", "selection=optimistic", "--out", str(out), "--no-plots",
                 "--report"]) == 0
    page = out / "report.html"
    dom = browse(tmp_path, page, "--dump-dom")
    assert attrs(dom, "html")["data-errors"] == "0"
    assert 'id="summary-table"' in dom and "selection=optimistic" in dom
    assert dom.count("<option") >= 2 + 2                     # two FCSs, their test runs


def test_animate_writes_a_gif(run_dir, tmp_path):
    from PIL import Image
    gif = tmp_path / "run.gif"
    assert main(["animate", str(run_dir / "fcs.json"), "--out", str(gif)]) == 0
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames > 5
