"""The interactive viewer (`softjax.viz`, `experiments.render.write_viewers`,
`experiments.view`): what the figure draws, the page-size bound, bad input, and the page in a
real browser (headless Chromium driven by selenium: no console errors, a 3D canvas that is
not blank, and a picture that changes when the time slider moves).

The browser test is skipped only where Chromium or its driver cannot be found (`.ci/run`
installs Debian's `chromium` and `chromium-driver` when they are missing). With
SOFTJAX_WRITE_DOCS=1 it also saves its screenshot as `docs/viewer.png` (the README's).
"""

from __future__ import annotations

import io
import os
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from softjax import mesh as meshlib
from softjax import physics, viz
from softjax.coevo import gait_muscle

ROOT = Path(__file__).resolve().parents[1]


def _firing_count(trace) -> int:
    """Segments drawn in a muscles trace (each is two points and a NaN gap)."""
    x = np.asarray(trace.x, float)
    return int(np.isfinite(x).sum()) // 2


def synthetic_rollout(body, frames: int, every: int = 2, seed: int = 0, travel=0.05):
    """Frames of `body` gliding `travel` metres along +x, jittered by 1 mm, and the
    centroid at every step: the viewer's input without a simulation."""
    rng = np.random.default_rng(seed)
    rest = np.asarray(body.vertices, float)
    steps = np.arange(frames) * every
    glide = (steps / steps[-1])[:, None, None] * np.array([travel, 0.0, 0.0])
    positions = rest[None] + glide + rng.normal(0.0, 1e-3, (frames,) + rest.shape)
    t = np.arange(steps[-1] + 1) / steps[-1]
    centroid = rest.mean(0) + t[:, None] * np.array([travel, 0.0, 0.0])
    return positions, steps, centroid


def gait(body, count=10, period=40.0):
    pairs = meshlib.gait_muscle_initial(body)[:count]
    return physics.Muscles.create(pairs=pairs, period=period,
                                  phase=np.linspace(0, period, len(pairs), endpoint=False),
                                  duty=0.5)


# -------------------------------------------------------------------- the figure
def test_figure_draws_firing_muscles_track_and_readout():
    body = meshlib.caterpillar("low")
    muscles = gait(body)
    positions, steps, centroid = synthetic_rollout(body, 21, every=4)
    clip = viz.clip(body, positions, steps, centroid, 1 / 60, muscles=muscles, label="best")
    fig = viz.figure(clip, title="test")
    assert len(fig.frames) == 21 and len(fig.layout.sliders[0].steps) == 21
    assert [b.label for b in fig.layout.updatemenus[0].buttons] == ["▶ play", "❚❚ pause"]
    firing = viz.muscle_firing(muscles, steps)
    names = [t.name for t in fig.data]
    on, off = names.index("muscle firing"), names.index("muscle idle")
    for frame, want in zip(fig.frames, firing, strict=True):
        by_trace = dict(zip(frame.traces, frame.data, strict=True))
        assert _firing_count(by_trace[on]) == want.sum()
        assert _firing_count(by_trace[off]) == len(want) - want.sum()
    assert 0 < firing.sum() < firing.size  # some fire and some rest: the check is real
    # The readout: frame, seconds and distance so far (5 cm at the end, in cm).
    last = fig.frames[-1].layout.annotations[0].text
    assert "frame 21/21" in last and f"t = {steps[-1] / 60:.2f} s" in last
    assert "moved 5.00 cm" in last
    start = fig.data[names.index("start line")]
    assert np.allclose(np.asarray(start.x, float)[:2], 0.0)  # the start line is at x = 0
    track = fig.data[names.index("centroid track")]
    assert np.asarray(track.x, float)[-1] == pytest.approx(5.0, abs=1e-3)  # cm, forward


def test_stiffness_phase_colours_the_body():
    body = meshlib.box(3, 2, 1, cell=0.05)
    positions, steps, centroid = synthetic_rollout(body, 20, every=5)
    cycle = physics.StiffnessCycle(period=40.0, low=0.8)
    fig = viz.figure(viz.clip(body, positions, steps, centroid, 1 / 60,
                              stiffness_cycle=cycle))
    body_trace = next(i for i, t in enumerate(fig.data) if t.type == "mesh3d" and
                      t.name == "body")
    colours = [dict(zip(f.traces, f.data, strict=True))[body_trace].color for f in fig.frames]
    soft = np.mod(steps, 40) >= 20
    assert [c == colours[1] for c in colours] != [True] * len(colours)  # it changes
    assert all((c == colours[int(np.argmax(soft))]) == s for c, s in zip(colours, soft,
                                                                          strict=True))
    texts = [f.layout.annotations[0].text for f in fig.frames]
    assert all(("stiffness 80 %" in t) == s for t, s in zip(texts, soft, strict=True))


def test_generations_share_one_timeline_in_lanes():
    body = meshlib.caterpillar("low")
    clips = []
    for seed in range(3):
        positions, steps, centroid = synthetic_rollout(body, 10, seed=seed)
        clips.append(viz.clip(body, positions, steps, centroid, 1 / 60, muscles=gait(body),
                              label=f"generation {seed + 1}"))
    fig = viz.figure(clips)
    bodies = [t for t in fig.data if t.type == "mesh3d" and t.name.startswith("generation")]
    assert len(bodies) == 3
    lanes = [(np.asarray(t.y, float).min(), np.asarray(t.y, float).max()) for t in bodies]
    assert all(hi < lo for (_, hi), (lo, _) in zip(lanes, lanes[1:], strict=False))
    assert fig.frames[0].layout.annotations[0].text.count("generation") == 3


@pytest.mark.parametrize("make", [lambda: meshlib.box(10, 5, 4, cell=0.03),
                                  lambda: meshlib.caterpillar("med")],
                         ids=["box_1000_tets", "caterpillar_1030_tets"])
def test_800_frames_of_a_1000_tet_body_fit_in_10_mb(tmp_path, make):
    body = make()
    tets = int(np.asarray(body.tet_mask).sum())
    assert 1000 <= tets <= 1050
    positions, steps, centroid = synthetic_rollout(body, 800)
    clip = viz.clip(body, positions, steps, centroid, 1 / 60, muscles=gait(body))
    fig = viz.figure(clip)
    size = viz.write_html(fig, tmp_path / "viewer.html")
    assert size == (tmp_path / "viewer.html").stat().st_size <= viz.PAGE_LIMIT_BYTES
    kept = [int(round(float(s.label) * 60)) for s in fig.layout.sliders[0].steps]
    assert kept[0] == 0 and kept[-1] == steps[-1]  # first and last frames kept
    assert len(fig.frames) >= 400  # thinned, not gutted
    assert np.all(np.diff(kept) > 0)


def test_bad_input_is_refused(tmp_path):
    body = meshlib.box(2, 1, 1, cell=0.05)
    positions, steps, centroid = synthetic_rollout(body, 5)
    with pytest.raises(ValueError, match=r"frames must have shape \(T >= 1, 12, 3\).*got "
                                         r"\(5, 11, 3\)"):
        viz.clip(body, positions[:, :-1], steps, centroid, 1 / 60)
    with pytest.raises(ValueError, match="frame_steps must be 5 integers"):
        viz.clip(body, positions, steps[:-1], centroid, 1 / 60)
    with pytest.raises(ValueError, match="centroid must have shape"):
        viz.clip(body, positions, steps, centroid[:3], 1 / 60)
    with pytest.raises(ValueError, match="dt must be a positive number of seconds, got 0"):
        viz.clip(body, positions, steps, centroid, 0)
    with pytest.raises(ValueError, match="not both"):
        viz.clip(body, positions, steps, centroid, 1 / 60, muscles=gait(body, 2),
                 stiffness_cycle=physics.StiffnessCycle())
    one = viz.clip(body, positions, steps, centroid, 1 / 60)
    other = viz.clip(body, positions[:4], steps[:4], centroid, 1 / 60)
    with pytest.raises(ValueError, match="same frame steps and dt"):
        viz.figure([one, other])
    with pytest.raises(ValueError, match="max_frames must be an int >= 2"):
        viz.figure(one, max_frames=1)
    with pytest.raises(ValueError, match="more than max_bytes=1000"):
        viz.write_html(viz.figure(one), tmp_path / "small.html", max_bytes=1000)
    assert not list(tmp_path.iterdir())  # nothing left behind


def test_pick_generations_spreads_first_to_last():
    from experiments import render

    history = [{"generation": g, "genome": [g]} for g in range(1, 21)]
    picks = [b["generation"] for b in render.pick_generations(history, 6)]
    assert picks[0] == 1 and picks[-1] == 20 and len(picks) == 6 == len(set(picks))
    assert render.pick_generations(history[:3], 6) == history[:3]
    # A best carried over unchanged (same genome, any fitness) is shown once.
    same = [{"generation": g, "genome": [g // 5], "fitness": g} for g in range(1, 21)]
    picks = [b["generation"] for b in render.pick_generations(same, 6)]
    assert picks == [1, 5, 10, 15, 20]
    with pytest.raises(ValueError, match="count must be an int >= 2, got 1"):
        render.pick_generations(history, 1)


def test_best_log_drops_generations_after_the_checkpoint(tmp_path):
    from experiments import outputs

    log = outputs.BestLog(tmp_path)
    for g in range(1, 6):
        log.append({"generation": g, "genome": [g]})
    resumed = outputs.BestLog(tmp_path, start_generation=3)  # checkpoint after generation 3
    resumed.append({"generation": 4, "genome": [40]})
    rows = outputs.read_rows(tmp_path / "generations.jsonl")
    assert [(r["generation"], r["genome"]) for r in rows] == [(1, [1]), (2, [2]), (3, [3]),
                                                             (4, [40])]
    outputs.BestLog(tmp_path, start_generation=0)  # a fresh run starts an empty file
    assert outputs.read_rows(tmp_path / "generations.jsonl") == []


# -------------------------------------------------------------------- in a real browser
def _browser():
    """(chromium, chromedriver) paths, or a pytest skip saying what is missing."""
    pytest.importorskip("selenium", reason="selenium is not installed (pip install -e "
                                           "'.[dev]')")
    chromium = next((shutil.which(n) for n in ("chromium", "chromium-browser",
                                               "google-chrome") if shutil.which(n)), None)
    driver = shutil.which("chromedriver") or next(
        (p for p in ("/usr/lib/chromium/chromedriver", "/usr/bin/chromedriver")
         if os.path.exists(p)), None)
    if chromium is None or driver is None:
        pytest.skip(f"no Chromium to test the viewer in (chromium: {chromium}, chromedriver: "
                    f"{driver}); .ci/run installs Debian's chromium and chromium-driver, or "
                    f"run: apt-get install -y chromium chromium-driver")
    return chromium, driver


@pytest.fixture(scope="module")
def browser():
    chromium, driver_path = _browser()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                 # WebGL without a GPU: the software rasteriser
                 "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--window-size=1100,760", "--hide-scrollbars"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(driver_path), options=options)
    yield driver
    driver.quit()


def _png(data: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB")).astype(int)


def _simulated_page(path) -> int:
    """A real rollout of the low caterpillar dropped from 2 cm with its ten gait muscles
    (90 steps at the gait schemes' settings, a few seconds), as the app's export writes it."""
    body = meshlib.translate(meshlib.caterpillar("low"), (0.0, 0.0, 0.02))
    muscles = gait(body, period=30.0)
    every = 6
    out = physics.simulate(body, physics.Material.best_guess(), 90, muscles=muscles,
                           config=gait_muscle.SIM, record_every=every)
    frames = np.asarray(out.frames)
    clip = viz.clip(body, frames, np.arange(len(frames)) * every, np.asarray(out.centroid),
                    1 / 60, muscles=muscles, label="best")
    fig = viz.figure(clip, title="caterpillar, ten muscles")
    return viz.write_html(fig, path, page_title="softjax viewer test")


def test_viewer_page_plays_in_chromium(browser, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    page = tmp_path / "viewer.html"
    _simulated_page(page)
    html = page.read_text()
    # Offline: every script inline (no <script src=...>), no external stylesheet.
    assert not re.search(r"<script[^>]*\ssrc=", html) and not re.search(r"<link[^>]*href=", html)

    browser.get_log("browser")  # drop anything from an earlier page
    browser.get(page.as_uri())
    WebDriverWait(browser, 60).until(lambda d: d.execute_script(
        "const g = document.getElementById('softjax-viewer');"
        "return !!(g && g._fullLayout && document.querySelector('.gl-container canvas'))"))
    time.sleep(1.0)  # the first WebGL draw
    canvas = browser.find_element(By.CSS_SELECTOR, "#softjax-viewer .gl-container canvas")
    before = _png(canvas.screenshot_as_png)
    # Not blank: the body's blue is there, among several colours.
    bluish = (before[..., 2] - before[..., 0] > 40) & (before[..., 2] > 100)
    assert bluish.mean() > 0.01, f"only {bluish.mean():.4f} of the canvas is the body's blue"
    assert before.reshape(-1, 3).std(0).max() > 10

    rail = browser.find_element(By.CSS_SELECTOR, "#softjax-viewer .slider-rail-rect")
    # Offsets are from the element's centre: 0.4 of the width right of it is ~90 %.
    ActionChains(browser).move_to_element_with_offset(
        rail, int(0.4 * rail.size["width"]), 0).click().perform()
    WebDriverWait(browser, 20).until(lambda d: d.execute_script(
        "return document.getElementById('softjax-viewer').layout.sliders[0].active > 0"))
    time.sleep(1.0)
    after = _png(canvas.screenshot_as_png)
    active = browser.execute_script(
        "return document.getElementById('softjax-viewer').layout.sliders[0].active")
    readout = browser.execute_script(
        "return document.getElementById('softjax-viewer').layout.annotations[0].text")
    assert active >= 10 and f"frame {active + 1}/16" in readout
    changed = np.abs(after - before).sum(-1) > 30
    assert changed.mean() > 0.005, f"only {changed.mean():.4f} of the canvas changed"

    severe = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not severe, severe
    if os.environ.get("SOFTJAX_WRITE_DOCS") == "1":
        browser.save_screenshot(str(ROOT / "docs" / "viewer.png"))
