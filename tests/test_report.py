"""The HTML report, opened in a real headless browser, and the GIF of a saved FCS.

The page is checked by what it draws (the SVG in the DOM, mapped back from pixels to
centimetres and values), at several frames of its animation, against oracles
computed here: the representative learner's greedy test runs recomputed with
``fqjax.rollout`` from ``result.npz``, the firing strengths with
``fqjax.firing_strengths``, the policy with ``fqjax.deploy`` from ``fcs.json``, and
the curves from ``blocks.csv`` / ``trials.csv``; never from the page's own JSON.
"""
import json
import math
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser
from types import SimpleNamespace

import numpy as np
import pytest

from fqjax.app.cli import main

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None and os.environ.get("FQJAX_REQUIRE_BROWSER") == "1":   # CI: must run
    raise RuntimeError("FQJAX_REQUIRE_BROWSER=1 but no chromium on PATH")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
needs_browser = pytest.mark.skipif(CHROMIUM is None,
                                   reason="needs Chromium (.ci/run installs it)")
TICK_MS = 80          # the page's animation: one step per 80 ms (virtual time here)


def _chromium(profile, page, fragment, extra, budget):
    return [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", f"--virtual-time-budget={budget}",
            *extra, f"file://{page}#{fragment}"]


def browse(tmp_path, page, *extra, budget=30000, fragment="autoplay"):
    """Runs Chromium on ``page#fragment`` with ``budget`` ms of virtual time
    (``#autoplay`` plays test run 0; the default budget plays it to its end)."""
    out = subprocess.run(_chromium(tmp_path / "chromium", page, fragment, extra, budget),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def browse_all(tmp_path, page, visits):
    """``{name: DOM}`` of each ``name: (fragment, budget, *flags)`` visit, the browsers
    run at once."""
    procs = {name: subprocess.Popen(_chromium(tmp_path / f"chromium-{name}", page, frag,
                                              ["--dump-dom", *flags], budget),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for name, (frag, budget, *flags) in visits.items()}
    doms = {}
    for name, p in procs.items():
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err[-2000:]
        doms[name] = Dom(out)
    return doms


def attrs(dom, tag):
    head = re.search(rf"<{tag}\b([^>]*)>", dom).group(1)
    return dict(re.findall(r'([\w-]+)="([^"]*)"', head))


class Dom(HTMLParser):
    """The dumped DOM as a flat list of elements: tag, attributes, text content and the
    ids of the elements it is inside."""
    VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta",
            "source", "track", "wbr"}

    def __init__(self, text):
        super().__init__(convert_charrefs=True)
        self.els, self.stack, self.raw = [], [], text
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        e = SimpleNamespace(tag=tag, a=dict(attrs), text="",
                            inside={s.a["id"] for s in self.stack if "id" in s.a})
        self.els.append(e)
        if tag not in self.VOID:
            self.stack.append(e)

    def handle_startendtag(self, tag, attrs):
        self.handle_starttag(tag, attrs)
        if tag not in self.VOID:
            self.stack.pop()

    def handle_endtag(self, tag):
        for k in range(len(self.stack) - 1, -1, -1):
            if self.stack[k].tag == tag:
                del self.stack[k:]
                return

    def handle_data(self, data):
        for s in self.stack:
            s.text += data

    def id(self, name):
        found = [e for e in self.els if e.a.get("id") == name]
        assert len(found) == 1, f"{len(found)} elements with id {name!r}"
        return found[0]

    def inside(self, name, tag=None, cls=None):
        return [e for e in self.els if name in e.inside and (tag is None or e.tag == tag)
                and (cls is None or e.a.get("class") == cls)]


def points(s):
    """An SVG ``points`` attribute as f64[n, 2]."""
    return np.array([[float(v) for v in p.split(",")] for p in s.split()]).reshape(-1, 2)


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert main(["train", "--selection", "optimistic", "--learners", "48", "--blocks", "8",
                 "--out", str(out), "--report"]) == 0
    return out


@pytest.fixture(scope="module")
def oracle(run_dir):
    """The representative learner (it succeeds from every test start, median test payoff
    among those) and its greedy test runs, recomputed here from ``result.npz``."""
    import jax

    import fqjax
    import fqjax.deploy
    from fqjax.env.registry import resolve
    with np.load(run_dir / "test.npz") as t:
        pay, suc = t["test_payoff"], t["test_success"]
    ok = np.flatnonzero(suc.all(axis=1))
    assert ok.size > 0, "no learner succeeds from every test start: nothing to check"
    mean = pay.mean(axis=1)
    i = json.loads((run_dir / "summary.json").read_text())["representative"]
    assert i in ok and mean[i] == np.sort(mean[ok])[ok.size // 2]     # (ties: any of them)
    result = fqjax.load_result(run_dir / "result.npz")
    env = resolve(result.env)
    runs = []
    for j in range(min(env.num_test_starts, 3)):
        r = jax.device_get(fqjax.rollout(result, i, index=j))
        n = int(r.steps)
        obs = np.asarray(r.obs, np.float32)[:n + 1]
        phi = np.asarray(fqjax.firing_strengths(obs.T, result.config)).T     # [steps + 1, rules]
        runs.append(SimpleNamespace(n=n, poses=np.asarray(r.poses, np.float64)[:n + 1],
                                    commands=np.asarray(r.commands)[:n], obs=obs, phi=phi,
                                    success=bool(r.success), payoff=float(r.payoff)))
    e = jax.tree.map(lambda x: np.asarray(x)[i], result.params).env
    pitch = SimpleNamespace(**{k: float(getattr(e, k)) for k in (
        "field_width", "field_height", "ball_x", "ball_y", "fov")})
    assert runs[0].n >= 10 and runs[0].success, "test run 0 too short to animate"
    return SimpleNamespace(i=i, learner=int(result.learner_ids[i]), runs=runs, pitch=pitch,
                           names=list(env.command_names), obs_names=list(env.obs_names),
                           winners=np.asarray(result.best_fcs[i]),
                           fcs=fqjax.deploy.load(run_dir / "fcs.json"))


@pytest.fixture(scope="module")
def frames(run_dir, oracle, tmp_path_factory):
    """The page's DOM at several frames: ``#autoplay`` stopped early and midway by
    the virtual-time budget and played to its end (and a screenshot of it);
    ``#run=J&step=K`` links to the first step of run 0 and the middle of the last run."""
    tmp = tmp_path_factory.mktemp("browse")
    n0, n1 = oracle.runs[0].n, oracle.runs[-1].n
    visits = {"early": ("autoplay", TICK_MS * max(2, n0 // 4)),
              "middle": ("autoplay", TICK_MS * (n0 // 2)),
              "end": ("autoplay", 30000, "--window-size=1300,1400",
                      f"--screenshot={tmp / 'shot.png'}"),
              "start": ("step=0", 500),
              "other-run": (f"run={len(oracle.runs) - 1}&step={n1 // 2}", 500)}
    doms = browse_all(tmp, run_dir / "report.html", visits)
    doms["shot"] = tmp / "shot.png"
    for name in visits:
        dom = doms[name]
        assert attrs(dom.raw, "html")["data-errors"] == "0", f"the page logged an error ({name})"
    return doms, visits


def check_frame(dom, o, j, k):
    """What the pitch and the text panel show is test run ``j`` of the oracle at step ``k``."""
    run, p = o.runs[j], o.pitch
    x, y, h = run.poses[k]
    where = f"test run {j}, step {k}: rollout pose ({x:.2f} cm, {y:.2f} cm, {h:.3f} rad)"
    # Pixels -> cm from the drawn field (its size in cm is the env's).
    field = dom.inside("pitch", "rect")[0]
    S = float(field.a["width"]) / p.field_width
    assert float(field.a["height"]) == pytest.approx(S * p.field_height)

    def cm(px):
        return np.stack([px[:, 0] / S, p.field_height - px[:, 1] / S], axis=1)

    ball = dom.id("ball").a
    assert cm(np.array([[float(ball["cx"]), float(ball["cy"])]]))[0] == pytest.approx(
        [p.ball_x, p.ball_y], abs=1e-3), "ball drawn off its place"
    shown = dom.id("stepno").text
    assert shown.split() == ["step", str(k), "/", str(run.n)], f"shows {shown!r}; {where}"
    # The robot: a triangle, nose 10 cm ahead of its pose, back corners 6 cm behind, 6 cm aside.
    tri = cm(points(dom.id("robot").a["points"]))
    assert tri.shape == (3, 2)
    nose, back = tri[0], (tri[1] + tri[2]) / 2
    pos = back + (nose - back) * 6 / 16
    heading = math.atan2(*(nose - back)[::-1])
    assert np.hypot(*(pos - [x, y])) < 0.02, f"robot drawn at {pos.round(2)}; {where}"
    assert abs(wrap(heading - h)) < 1e-3, f"robot drawn heading {heading:.3f} rad; {where}"
    c, s = math.cos(h), math.sin(h)
    want = [[x + a * c - b * s, y + a * s + b * c] for a, b in ((10, 0), (-6, 6), (-6, -6))]
    assert np.abs(tri - want).max() < 0.02, f"robot triangle misshapen {tri.round(2)}; {where}"
    # Its path: the poses of steps 0..k.
    path = dom.id("path").a.get("points", "")
    path = cm(points(path)) if path else np.zeros((0, 2))
    assert len(path) == k + 1, f"path has {len(path)} points; {where}"
    assert np.abs(path - run.poses[:k + 1, :2]).max() < 0.02, f"path off the poses; {where}"
    # The camera's field of view: a wedge from the robot, edges at heading -/+ fov, 60 cm.
    d = dom.id("fov").a["d"]
    num = r"(-?[\d.]+(?:e-?\d+)?)"
    m = re.fullmatch(rf"M{num},{num} L{num},{num} A{num},{num} 0 0 0 {num},{num} Z", d)
    assert m, f"fov wedge path {d!r}"
    v = np.array([float(g) for g in m.groups()])
    apex, e1, e2 = cm(v[[0, 1, 2, 3, 6, 7]].reshape(3, 2))
    assert np.hypot(*(apex - [x, y])) < 0.02, f"fov wedge apex at {apex.round(2)}; {where}"
    for edge, want_angle in ((e1, h - p.fov), (e2, h + p.fov)):
        rel = edge - apex
        assert abs(np.hypot(*rel) - 60) < 0.02
        got = math.atan2(rel[1], rel[0])
        assert abs(wrap(got - want_angle)) < 1e-3, \
            f"fov edge at {got:.3f} rad, want {want_angle:.3f} (heading -/+ fov " \
            f"{p.fov:.3f}); {where}"
    assert v[4] == pytest.approx(60 * S) and v[5] == pytest.approx(60 * S)
    # The text panel: the inputs, the command and the rules that fired most at step k.
    lines = dom.id("now").text.split("\n")
    shown = re.findall(r"(\w+) (-?[\d.]+)", lines[0].removeprefix("inputs"))
    assert [nm for nm, _ in shown] == o.obs_names, f"{lines[0]!r}; {where}"
    assert np.abs(np.array([float(val) for _, val in shown]) - run.obs[k]).max() < 6e-4, \
        f"{lines[0]!r}, want {run.obs[k]}; {where}"
    if k == run.n:
        done = "command done: " + ("success" if run.success else "failed")
        assert lines[1:3] == [done, f"payoff {run.payoff:.3f}"], f"{lines[1:3]}; {where}"
        return
    assert lines[1] == f"command {o.names[run.commands[k]]}", \
        f"{lines[1]!r}, want {o.names[run.commands[k]]}; {where}"
    assert lines[2] == "rules that fired most:", f"{lines[2]!r}; {where}"
    fired = [re.fullmatch(r"  rule (\d+) \(φ ([\d.]+)\): IF (.+) THEN (\w+)", ln)
             for ln in lines[3:]]
    assert fired and all(fired), f"rules that fired: {lines[3:]}; {where}"
    phi = run.phi[k]
    top = min(3, int((phi > 0).sum()))
    rules = [int(f.group(1)) for f in fired]
    assert len(rules) == top and len(set(rules)) == top, f"rules {rules}; {where}"
    floor = np.sort(phi)[-top] - 1e-6     # the top-3 strengths (ties either way)
    assert all(phi[r] >= floor for r in rules), \
        f"shown rules {rules} (phi {phi[rules].round(3)}), strongest " \
        f"{np.argsort(-phi)[:3]} (phi {np.sort(phi)[::-1][:3].round(3)}); {where}"
    assert list(phi[rules]) == sorted(phi[rules], reverse=True), \
        f"rules {rules} not strongest first (phi {phi[rules].round(3)}); {where}"
    for f, r in zip(fired, rules):
        assert abs(float(f.group(2)) - phi[r]) < 6e-3, f"rule {r}: shown {f.group(2)}; {where}"
        assert f.group(4) == o.names[o.winners[r]], f"rule {r}'s THEN; {where}"


@needs_browser
def test_report_plays_in_a_browser(run_dir, oracle, frames):
    """The page loads with no error and fetches nothing; ``#autoplay`` plays test run 0
    of the representative to its end and shows the last frame as the rollout's.

    Catches: the animation stopping short (``step < run.steps - 1``); the last frame
    drawn off the rollout's last pose (y not flipped, robot offset, heading sign
    flipped, fov wedge at a wrong angle or apex); another learner's FCS shown
    (``_fcs_view(result, rep + 1)``)."""
    page = run_dir / "report.html"
    text = page.read_text()
    assert "http://" not in text.replace("http://www.w3.org/2000/svg", "")   # nothing fetched
    assert "https://" not in text
    doms, _ = frames
    dom = doms["end"]
    body = attrs(dom.raw, "body")
    assert body["data-ready"] == "1" and body.get("data-finished") == "success", \
        "autoplay did not play test run 0 to its end"
    assert f"learner {oracle.learner} (representative)" in dom.id("fcs-pick").text
    check_frame(dom, oracle, 0, oracle.runs[0].n)
    assert len(dom.inside("rule-table", "tr")) == len(oracle.winners) + 1   # rules + header
    import matplotlib.image
    img = matplotlib.image.imread(doms["shot"])
    assert img.shape[0] >= 1000 and img.std() > 0.05       # a drawn page, not a blank one


@needs_browser
@pytest.mark.parametrize("name", ["start", "other-run"])
def test_report_draws_the_frame_a_link_names(oracle, frames, name):
    """``#run=J&step=K`` shows test run J at step K: the robot, its path, its field of
    view and the text panel are the recomputed rollout's at that step.

    Catches (each a one-line bug in the page's JS): y not flipped (``sy = y => y * S``),
    the robot offset (``x + 5 + ...``) or its heading's sign flipped (``Math.sin(-h)``),
    the path not drawn (``points`` never set) or drawn to the end from step 0
    (``run.poses.slice(0)``), the fov wedge at a wrong angle (``h - p.fov / 2``) or
    apex, an empty "rules that fired" list (``[].map(``), the fired rules of the
    previous step or the weakest ones (``np.argsort(phi)``), the previous step's
    command, the link's step ignored."""
    doms, visits = frames
    frag = dict(kv.split("=") for kv in visits[name][0].split("&"))
    check_frame(doms[name], oracle, int(frag.get("run", 0)), int(frag["step"]))


@needs_browser
def test_report_animation_passes_through_every_frame(oracle, frames):
    """``#autoplay`` stopped early and midway (virtual time) shows an intermediate step,
    about one per 80 ms played, drawn as the rollout's pose at that step.

    Catches: the animation jumping to its last frame (``step = run.steps``) or
    skipping steps (``step += 2``), and every drawing bug above at these frames (the
    path drawn to the end, the fired rules of the previous step, ...)."""
    doms, visits = frames
    n, seen = oracle.runs[0].n, []
    for name in ("early", "middle"):
        dom, budget = doms[name], visits[name][1]
        k = int(dom.id("stepno").text.split()[1])
        assert 0 < k < n, f"after {budget} ms of {n * TICK_MS} the animation shows step {k}"
        # (page loading takes up to about two ticks of virtual time before play starts)
        assert -1 <= k - budget / TICK_MS <= 4, f"step {k} after {budget} ms"
        check_frame(dom, oracle, 0, k)
        seen.append(k)
    assert seen[0] < seen[1]


@needs_browser
def test_report_learning_curve_plots_the_blocks(run_dir, frames):
    """The curve's mean line has one point per block at the block's tick, its height on
    the drawn axis the block's mean payoff in ``blocks.csv``; the band is its 95% CI,
    the faint line the per-trial payoff of ``trials.csv``.

    Catches: a wrong column plotted (``Y(b.success)``), the points a block off
    (``X(i)``), the band's upper bound drawn from ``payoff_lo``."""
    from fqjax.app.report import _read_csv
    dom = frames[0]["end"]
    blocks, trials = _read_csv(run_dir / "blocks.csv"), _read_csv(run_dir / "trials.csv")
    col = lambda rows, k: np.array([float(r[k]) for r in rows])  # noqa: E731
    grid = sorted(float(e.a["y1"]) for e in dom.inside("curve-svg", "line")
                  if e.a["y1"] == e.a["y2"])
    labels = [e.text for e in dom.inside("curve-svg", "text")]
    assert len(grid) == 5 and all(f"{v:.2f}" in labels for v in (0, 0.25, 0.5, 0.75, 1))
    y1, y0 = grid[0], grid[-1]                 # the gridlines of 1 (top) and 0 (bottom)
    value = lambda py: (y0 - py) / (y0 - y1)  # noqa: E731
    ticks = {int(e.text): float(e.a["x"]) for e in dom.inside("curve-svg", "text")
             if e.text.isdigit()}
    nb = len(blocks)
    assert sorted(ticks) == list(range(1, nb + 1))
    mean, = dom.inside("curve-svg", "polyline", "curve-mean")
    pts = points(mean.a["points"])
    assert len(pts) == nb, f"{len(pts)} points for {nb} blocks"
    assert pts[:, 0] == pytest.approx([ticks[b] for b in range(1, nb + 1)])
    assert value(pts[:, 1]) == pytest.approx(col(blocks, "payoff"), abs=1e-4), \
        "the mean line is not blocks.csv's payoff"
    band, = dom.inside("curve-svg", "polygon", "curve-band")
    pts = points(band.a["points"])
    assert len(pts) == 2 * nb
    assert value(pts[:nb, 1]) == pytest.approx(col(blocks, "payoff_hi"), abs=1e-4)
    assert value(pts[nb:, 1]) == pytest.approx(col(blocks, "payoff_lo")[::-1], abs=1e-4)
    faint, = dom.inside("curve-svg", "polyline", "curve-trials")
    pts = points(faint.a["points"])
    assert len(pts) == len(trials)
    assert value(pts[:, 1]) == pytest.approx(col(trials, "payoff"), abs=1e-4)


@needs_browser
def test_report_policy_map_is_the_fcs_greedy_command(oracle, frames):
    """Every cell of the policy map has the colour of the command ``fqjax.deploy``
    gives for ``fcs.json`` at that cell's (distance, ball angle), goal angle 0: cells
    left to right over distance 0..200 cm, bottom to top over ball angle -90..90 deg.

    Catches: the map transposed (``x: j * cw, y: (nx - 1 - i) * ch``) or flipped
    (``y: j * ch``), the legend's colours shifted (``COLORS[(k + 1) % 10]``), another
    learner's FCS shown."""
    import fqjax.deploy
    dom = frames[0]["end"]
    rects = dom.inside("policy-svg", "rect")
    legend = {}                         # colour -> command: a swatch, then its name
    texts = [e for e in dom.inside("policy-svg", "text") if e.text in oracle.names]
    swatches = [e for e in rects if e.a["width"] == e.a["height"]]
    assert len(swatches) == len(texts) == len(oracle.names)
    for sw, t in zip(swatches, texts):
        assert float(t.a["y"]) - float(sw.a["y"]) == pytest.approx(9)
        legend[sw.a["fill"]] = oracle.names.index(t.text)
    assert len(legend) == len(oracle.names)
    cells = [e for e in rects if e not in swatches]
    assert all(e.a["fill"] in legend for e in cells), "a cell's colour is no command's"
    w, h = float(cells[0].a["width"]), float(cells[0].a["height"])
    ix = np.array([round(float(e.a["x"]) / w) for e in cells])
    iy = np.array([round(float(e.a["y"]) / h) for e in cells])
    nx, ny = ix.max() + 1, iy.max() + 1
    assert ix.min() == 0 and iy.min() == 0 and len(cells) == nx * ny
    drawn = np.full((ny, nx), -1)
    drawn[ny - 1 - iy, ix] = [legend[e.a["fill"]] for e in cells]   # row 0 at the bottom
    axis = " ".join(e.text for e in dom.inside("policy-svg", "text"))
    assert "distance 0.00 .. 200.00" in axis and "ball_angle -1.57 .. 1.57" in axis
    fcs = oracle.fcs
    xx, yy = np.meshgrid(np.linspace(0, 200, nx), np.linspace(-np.pi / 2, np.pi / 2, ny))
    obs = np.stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)], axis=1).astype(np.float32)
    assert fcs.inputs == ["distance", "ball_angle", "goal_angle"] and fcs.centers[2][1] == 0
    want = fqjax.deploy.Controller(fcs).command(obs).reshape(ny, nx)
    assert len(np.unique(want)) >= 3, "a near-constant policy would check little"
    bad = np.argwhere(drawn != want)
    assert len(bad) == 0, f"{len(bad)} of {want.size} cells differ, e.g. (row, col) " \
                          f"{bad[:3].tolist()}: drawn {drawn[tuple(bad[0])]}, " \
                          f"want {want[tuple(bad[0])]}"


@needs_browser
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
