"""The browser page, driven by headless Chromium (Selenium, the system chromium + chromedriver):
upload a clip, scrub to a frame, click keypoints (and drag one to fix it), type the prompt, set
the guidance scales and edits, submit, wait for the job, download and check the BVH.

Needs the `selenium` package and /usr/bin/chromium + /usr/bin/chromedriver (`make
browser-deps`); skipped without them outside CI."""
from __future__ import annotations

import json
import os
import shutil
import time
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.server_harness import CUE_MODEL, ServerProcess, bvh_frames

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
CHROME_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--no-first-run", "--window-size=1200,1400")


def _need_browser():
    missing = []
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing.append("the selenium package")
    for p in (CHROMIUM, CHROMEDRIVER):
        if not (os.path.exists(p) or shutil.which(Path(p).name)):
            missing.append(p)
    if missing:
        msg = "browser test needs " + ", ".join(missing)
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)


def webm_clip(tmp: Path):
    """The synthetic figure (known joints) rendered, then re-encoded as VP8 WebM: Chromium
    cannot decode OpenCV's mp4v MP4, and the page shows the clip in an HTML5 video."""
    from anyact_runtime.testing.synthetic import procedural_figure, render_clip
    cv2.setNumThreads(1)
    clip = render_clip(procedural_figure(40, 20.0, sway_m=0.1), tmp / "fig.mp4", fps=20.0, size=(428, 240))
    cap = cv2.VideoCapture(str(clip.path))
    out = tmp / "fig.webm"
    w = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"VP80"), 20.0, (428, 240))
    assert w.isOpened()
    n = 0
    while True:
        ok, f = cap.read()
        if not ok:
            break
        w.write(f)
        n += 1
    w.release()
    cap.release()
    assert n == 40
    return out, clip


@pytest.fixture
def browser():
    _need_browser()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM if os.path.exists(CHROMIUM) else shutil.which("chromium")
    for a in CHROME_FLAGS:
        opts.add_argument(a)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER if os.path.exists(CHROMEDRIVER)
                                              else shutil.which("chromedriver")), options=opts)
    driver.set_page_load_timeout(30)
    yield driver
    driver.quit()


def wait_for(fn, timeout=30.0, what="condition"):
    deadline = time.time() + timeout
    last = None
    while time.time() < deadline:
        try:
            last = fn()
            if last:
                return last
        except Exception as e:  # element not there yet
            last = e
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what} (last: {last!r})")


def open_page(d, srv):
    """The page of ``srv`` in the driver, once its health line says ready; returns el(id)."""
    from selenium.webdriver.common.by import By
    d.get(f"http://127.0.0.1:{srv.port}/")
    el = lambda i: d.find_element(By.ID, i)  # noqa: E731
    wait_for(lambda: "ready" in el("health").text, what="the health line")
    return el


def upload_clip(el, clip_path):
    """Choose the 40-frame ``webm_clip`` in the page's file input; returns once the server has
    probed it and its first frame is drawn."""
    el("video-file").send_keys(str(clip_path))
    wait_for(lambda: "40 frames" in el("video-info").text, what="the probe")
    wait_for(lambda: el("stage").get_attribute("data-ready") == "1", what="the first frame")


def clip_clicker(d, el, clip):
    """click_at(x, y): a click on the overlay at the clip's native pixel (x, y)."""
    from selenium.webdriver.common.action_chains import ActionChains
    overlay = el("overlay")
    w_css, h_css = d.execute_script("const r = arguments[0].getBoundingClientRect(); return [r.width, r.height];",
                                    overlay)
    W, H = clip.size

    def click_at(x, y):
        dx, dy = int(round(x * w_css / W - w_css / 2)), int(round(y * h_css / H - h_css / 2))
        ActionChains(d).move_to_element_with_offset(overlay, dx, dy).click().perform()
    return click_at


def test_upload_click_submit_download(browser, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    t0 = time.time()
    clip_path, clip = webm_clip(tmp_path)
    srv = ServerProcess(tmp_path / "data", workers=1).start()
    try:
        d = browser
        d.get(f"http://127.0.0.1:{srv.port}/")
        el = lambda i: d.find_element(By.ID, i)  # noqa: E731
        wait_for(lambda: "ready" in el("health").text, what="the health line")
        upload_clip(el, clip_path)

        # scrub to frame 10 with the keyboard on the range input
        frame = 10
        el("frame").click()
        el("frame").send_keys(Keys.HOME)
        for _ in range(frame):
            el("frame").send_keys(Keys.ARROW_RIGHT)
        wait_for(lambda: el("frame-number").text == str(frame), what="frame 10")
        wait_for(lambda: el("stage").get_attribute("data-ready") == "1", what="the seek")

        overlay = el("overlay")
        rect = d.execute_script("const r = arguments[0].getBoundingClientRect(); return [r.width, r.height];", overlay)
        w_css, h_css = rect
        W, H = clip.size

        def offset(x, y):  # native pixels -> offset from the overlay's centre (CSS px)
            return int(round(x * w_css / W - w_css / 2)), int(round(y * h_css / H - h_css / 2))

        names = [n for n, ok in zip(("root", "head", "l_elbow", "l_wrist", "r_elbow", "r_wrist", "l_knee",
                                     "l_ankle", "r_knee", "r_ankle"), clip.visible[frame]) if ok][:7]
        assert len(names) >= 5
        legend = [li.text for li in d.find_elements(By.CSS_SELECTOR, "#legend button")]
        assert [t.split()[0] for t in legend] == ["root", "head", "l_elbow", "l_wrist", "r_elbow", "r_wrist",
                                                  "l_knee", "l_ankle", "r_knee", "r_ankle"]
        want = {}
        for k, name in enumerate(names):
            x, y = clip.point(frame, name)
            dx, dy = offset(x, y)
            el(f"joint-{name}").click()
            if k == 0:  # misplace the first one, then drag it to the right place
                ActionChains(d).move_to_element_with_offset(overlay, dx + 30, dy).click().perform()
                ActionChains(d).move_to_element_with_offset(overlay, dx + 30, dy).click_and_hold() \
                    .move_by_offset(-15, 0).move_by_offset(-15, 0).release().perform()
            else:
                ActionChains(d).move_to_element_with_offset(overlay, dx, dy).click().perform()
            want[name] = (x, y)
        kp = json.loads(el("points-json").get_attribute("textContent"))
        assert kp["frame"] == frame and set(kp["points"]) == set(names), kp
        scale = W / w_css
        for name, (x, y) in want.items():
            px, py = kp["points"][name]
            tol = 1.5 * scale  # WebDriver moves the pointer to whole CSS pixels
            assert abs(px - x) <= tol and abs(py - y) <= tol, (name, (px, py), (x, y))

        el("text").send_keys("a person does jumping jacks")
        for i, v in (("cond-scale", "4"), ("cue-scale", "2"), ("jump-height", "1.2"), ("arm-spread", "10")):
            el(i).clear()
            el(i).send_keys(v)
        el("submit").click()
        wait_for(lambda: el("job-id").text not in ("", "–"), what="the job id")
        job_id = el("job-id").text
        final = wait_for(lambda: el("status").get_attribute("data-status") in ("done", "failed", "cancelled")
                         and el("status").get_attribute("data-status"), timeout=120, what="the job")
        job = srv.json("GET", f"/jobs/{job_id}")[1]
        assert job["options"] == {"seed": 0, "cond_scale": 4, "cue_scale": 2, "jump_height": 1.2, "arm_spread": 10}
        assert job["inputs"]["video"]["info"]["frame_count"] == 40 and job["inputs"]["keypoints"]["keyframes"] == 1
        if final == "failed" and not CUE_MODEL.is_file() and not os.environ.get("CI"):
            msg = el("message").text
            assert "mask_transformer_cue.onnx" in msg, msg  # the page shows the clear reason
            pytest.skip("the flow works up to generation; the cue adapter is not exported yet: " + msg[:120])
        assert final == "done", el("message").text
        href = wait_for(lambda: el("download-bvh").get_attribute("href"), what="the download link")
        assert href.endswith(f"/jobs/{job_id}/result.bvh")
        with urllib.request.urlopen(href, timeout=30) as r:
            data = r.read()
        assert bvh_frames(data, tmp_path) == job["result"]["frames"] == 40
        assert job["result"]["extract"]["path"] == "track"

        # the same request through the runtime directly gives the same bytes
        from anyact_runtime.generation.generator import generate
        m = generate(text="a person does jumping jacks", video=str(clip_path), keypoints=kp, seed=0, cond_scale=4.0,
                     cue_scale=2.0, jump_height=1.2, arm_spread=10.0)
        m.save_bvh(tmp_path / "direct.bvh")
        assert (tmp_path / "direct.bvh").read_bytes() == data
        assert np.isfinite(m.joints()).all()
        print(f"\n[browser] flow took {time.time() - t0:.1f} s")
    finally:
        srv.stop()


def test_text_only_job_with_gif_preview_from_the_page(browser, tmp_path):
    """No clip: prompt + seconds + preview; the page shows progress, the GIF and the download."""
    from selenium.webdriver.common.by import By
    srv = ServerProcess(tmp_path / "data", workers=1).start()
    try:
        d = browser
        d.get(f"http://127.0.0.1:{srv.port}/")
        el = lambda i: d.find_element(By.ID, i)  # noqa: E731
        assert el("cond-scale").get_attribute("value") == "4" and el("cue-scale").get_attribute("value") == "2"
        el("text").send_keys("a person jumps in place")
        el("seconds").send_keys("1.6")
        el("seed").clear()
        el("seed").send_keys("3")
        el("preview").click()
        el("submit").click()
        final = wait_for(lambda: el("status").get_attribute("data-status") in ("done", "failed")
                         and el("status").get_attribute("data-status"), timeout=90, what="the job")
        assert final == "done", el("message").text
        job_id = el("job-id").text
        job = srv.json("GET", f"/jobs/{job_id}")[1]
        assert job["options"] == {"seed": 3, "cond_scale": 4, "cue_scale": 2, "seconds": 1.6, "preview": "gif"}
        href = el("download-bvh").get_attribute("href")
        with urllib.request.urlopen(href, timeout=30) as r:
            assert bvh_frames(r.read(), tmp_path) == 32
        if "preview.gif" in job["files"]:
            wait_for(lambda: d.execute_script("const i = document.getElementById('preview-img');"
                                              "return !i.hidden && i.complete && i.naturalWidth > 0;"),
                     what="the preview GIF")
        else:
            assert job["warnings"], job
        assert float(el("progress").get_attribute("value")) == 1.0
        wait_for(lambda: job_id[:8] in el("jobs-list").text, what="the recent jobs list")
    finally:
        srv.stop()


def test_no_empty_stage_or_slider_before_a_clip(browser, tmp_path):
    """Before a clip is chosen the page shows no black 300x150 box and no frame slider: the
    ``hidden`` attribute wins over the ``display`` rules of #stage and #scrub (issue 13)."""
    from selenium.webdriver.common.by import By
    srv = ServerProcess(tmp_path / "data", workers=1).start()
    try:
        d = browser
        d.get(f"http://127.0.0.1:{srv.port}/")
        el = lambda i: d.find_element(By.ID, i)  # noqa: E731
        wait_for(lambda: "ready" in el("health").text, what="the health line")
        for i in ("stage", "scrub", "keypoint-section"):
            display, w, h = d.execute_script(
                "const e = document.getElementById(arguments[0]); const r = e.getBoundingClientRect();"
                "return [getComputedStyle(e).display, r.width, r.height];", i)
            assert display == "none" and w == 0 and h == 0, (i, display, w, h)
            assert not el(i).is_displayed(), i
        # and once shown (hidden = false) the stage's own display rule applies again
        d.execute_script("document.getElementById('stage').hidden = false;"
                         "document.getElementById('scrub').hidden = false;")
        assert d.execute_script("return getComputedStyle(document.getElementById('stage')).display") == "inline-block"
        assert d.execute_script("return getComputedStyle(document.getElementById('scrub')).display") == "flex"
    finally:
        srv.stop()


def test_lost_spans_on_the_scrub_bar_and_a_keyframe_there(browser, tmp_path):
    """Issue 11 §2: a clip with a lost joint (l_wrist clicked at the very corner of the frame,
    where the tracker cannot follow it): the page draws the report's lost spans under the frame
    slider, exactly as the job result gives them; clicking the span seeks to its middle frame and
    selects the joint, the user clicks it there (a keyframe, marked on the bar too) and re-runs;
    the new job's report no longer has that frame lost."""
    from selenium.webdriver.common.by import By

    clip_path, clip = webm_clip(tmp_path)
    srv = ServerProcess(tmp_path / "data", workers=1).start()
    try:
        d = browser
        el = open_page(d, srv)
        assert not el("lost-bar").is_displayed() and not el("honesty").is_displayed()
        upload_clip(el, clip_path)
        click_at = clip_clicker(d, el, clip)

        names = [n for n in ("root", "head", "l_elbow", "r_elbow", "r_wrist", "l_knee", "r_knee")
                 if clip.visible[0, ("root", "head", "l_elbow", "l_wrist", "r_elbow", "r_wrist", "l_knee",
                                     "l_ankle", "r_knee", "r_ankle").index(n)]]
        for name in names:
            el(f"joint-{name}").click()
            click_at(*clip.point(0, name))
        el("joint-l_wrist").click()
        click_at(1.0, 1.0)  # the corner: lost at once, never re-acquired
        kp = json.loads(el("points-json").get_attribute("textContent"))
        assert kp["frame"] == 0 and set(kp["points"]) == set(names) | {"l_wrist"}, kp
        assert len(d.find_elements(By.CSS_SELECTOR, "#keyframe-marks .keyframe-mark")) == 1
        el("text").send_keys("a person does jumping jacks")

        def run_job(button):
            before = el("job-id").text
            el(button).click()
            wait_for(lambda: el("job-id").text not in ("", "–", before), what="a new job id")
            jid = el("job-id").text
            final = wait_for(lambda: el("status").get_attribute("data-status") in ("done", "failed", "cancelled")
                             and el("status").get_attribute("data-status"), timeout=120, what="the job")
            job = srv.json("GET", f"/jobs/{jid}")[1]
            if final == "failed" and not CUE_MODEL.is_file() and not os.environ.get("CI"):
                pytest.skip("the cue adapter is not exported yet: " + el("message").text[:120])
            assert final == "done", el("message").text
            return job

        job = run_job("submit")
        rep = job["result"]["extract"]["report"]
        assert rep["lost_spans"]["l_wrist"] and rep["lost_spans"]["l_wrist"][-1][1] == 39, rep
        wait_for(lambda: el("lost-bar").is_displayed(), what="the lost spans")
        drawn = {}
        for s in d.find_elements(By.CSS_SELECTOR, "#lost-bar .lost-span:not(.weak)"):
            drawn.setdefault(s.get_attribute("data-joint"), []).append(
                [int(s.get_attribute("data-first")), int(s.get_attribute("data-last"))])
        assert drawn == {j: v for j, v in rep["lost_spans"].items() if v}, (drawn, rep["lost_spans"])
        weak = [[int(s.get_attribute("data-first")), int(s.get_attribute("data-last"))]
                for s in d.find_elements(By.CSS_SELECTOR, "#lost-bar .lost-span.weak")]
        assert weak == rep["weak_spans"]
        assert "l_wrist" in el("lost-list").text and "of the cue is valid" in el("honesty-summary").text
        # the span sits where its frames are on the slider (inset by half the thumb, 8 px)
        a, b = rep["lost_spans"]["l_wrist"][-1]
        span = d.find_element(By.CSS_SELECTOR, f'#lost-bar .lost-span[data-joint="l_wrist"][data-first="{a}"]')
        bar = d.execute_script("const r = arguments[0].getBoundingClientRect(); return [r.left, r.width];", el("lost-bar"))
        sr = d.execute_script("const r = arguments[0].getBoundingClientRect(); return [r.left, r.right];", span)
        assert abs(sr[0] - (bar[0] + bar[1] * (a - 0.5) / 39)) <= 2 and abs(sr[1] - (bar[0] + bar[1])) <= 2, (sr, bar)

        # click the span: to its middle frame, l_wrist selected; click the wrist there; re-run
        span.click()
        mid = int(np.floor((a + b) / 2 + 0.5))  # the page's Math.round
        wait_for(lambda: el("frame-number").text == str(mid), what="the seek to the lost span")
        wait_for(lambda: el("stage").get_attribute("data-ready") == "1", what="the seek")
        assert el("joint-l_wrist").get_attribute("aria-pressed") == "true"
        assert f"Frame {mid}" in el("honesty-hint").text
        assert clip.visible[mid, 3]
        click_at(*clip.point(mid, "l_wrist"))
        kp = json.loads(el("points-json").get_attribute("textContent"))
        assert [k["frame"] for k in kp["keyframes"]] == [0, mid] and set(kp["keyframes"][1]["points"]) == {"l_wrist"}
        assert len(d.find_elements(By.CSS_SELECTOR, "#keyframe-marks .keyframe-mark")) == 2
        job2 = run_job("rerun")
        assert job2["inputs"]["keypoints"]["keyframes"] == 2
        rep2 = job2["result"]["extract"]["report"]
        lost2 = rep2["lost_spans"]["l_wrist"]
        assert not any(a2 <= mid <= b2 for a2, b2 in lost2), lost2
        assert sum(b2 - a2 + 1 for a2, b2 in lost2) < b - a + 1
        wait_for(lambda: all(not (int(s.get_attribute("data-first")) <= mid <= int(s.get_attribute("data-last")))
                             for s in d.find_elements(By.CSS_SELECTOR, '#lost-bar .lost-span[data-joint="l_wrist"]')),
                 what="the redrawn spans")
    finally:
        srv.stop()


def test_interpolated_spans_are_marked_apart_from_the_lost_ones(browser, tmp_path):
    """Issue 11 §2 with the gap fill: a done job's ``result.extract.interpolated_spans`` (joints
    placed between two close keyframes, not tracked) are drawn in their joint's row as paler
    ``.interp-span`` buttons, listed apart from the lost spans, and clicking one seeks to its
    middle frame with a hint that says the joint was not tracked there. A report with nothing
    lost but something interpolated is shown as fine, naming the interpolation."""
    from selenium.webdriver.common.by import By

    clip_path, clip = webm_clip(tmp_path)
    srv = ServerProcess(tmp_path / "data", workers=1).start()
    try:
        d = browser
        el = open_page(d, srv)
        upload_clip(el, clip_path)
        report = {"cue_valid_share": 0.9, "valid_share": {"l_wrist": 0.75}, "lost_spans": {"l_wrist": [[30, 39]]},
                  "weak_spans": [], "suggest_keyframes": []}
        job = {"status": "done", "result": {"extract": {"report": report,
                                                        "interpolated_spans": {"l_wrist": [[5, 12]], "head": [[20, 22]]}}}}
        rep = d.execute_script("const r = reportOf(arguments[0]); showHonesty(r, null); return r;", job)
        assert rep["interpolated_spans"] == job["result"]["extract"]["interpolated_spans"] and rep["lost_spans"]

        def spans(cls):
            return sorted((s.get_attribute("data-joint"), int(s.get_attribute("data-first")), int(s.get_attribute("data-last")))
                          for s in d.find_elements(By.CSS_SELECTOR, f"#lost-bar .{cls}"))
        assert spans("interp-span") == [("head", 20, 22), ("l_wrist", 5, 12)]
        assert spans("lost-span") == [("l_wrist", 30, 39)]  # the lost selectors do not see the interpolated ones
        rows = [r.get_attribute("data-joint") for r in d.find_elements(By.CSS_SELECTOR, "#lost-bar .lost-row")]
        assert rows == ["head", "l_wrist"]  # one row a joint
        text = el("lost-list").text
        assert "l_wrist (valid 75%) lost in frames 30–39" in text, text
        assert "head interpolated between keyframes (not tracked) in frames 20–22" in text, text
        assert "Paler spans" in el("honesty-summary").text and el("honesty").get_attribute("class") == ""
        d.find_element(By.CSS_SELECTOR, '#lost-bar .interp-span[data-joint="head"]').click()
        wait_for(lambda: el("frame-number").text == "21", what="the seek to the interpolated span")
        assert el("joint-head").get_attribute("aria-pressed") == "true"
        assert "Frame 21: head was not tracked here" in el("honesty-hint").text

        only_interp = {**report, "lost_spans": {}, "interpolated_spans": {"head": [[20, 22]]}}
        d.execute_script("showHonesty(arguments[0], null);", only_interp)
        assert el("honesty").get_attribute("class") == "ok" and spans("lost-span") == []
        assert "interpolated between close keyframes" in el("honesty-summary").text
        assert spans("interp-span") == [("head", 20, 22)] and el("lost-bar").is_displayed()
    finally:
        srv.stop()


def test_sparse_cue_job_marks_the_lost_spans_and_allow_sparse_goes_on(browser, tmp_path):
    """A cue under 60% valid fails the job (SparseCueError); the failed job keeps the honesty
    report (result.extract.report) beside its message, and the page draws the lost joints, their
    spans and the suggested frames from it; ticking "go on with a sparse cue" (options.allow_sparse) and re-running gives a
    done job whose report the page draws."""
    from selenium.webdriver.common.by import By

    clip_path, clip = webm_clip(tmp_path)
    srv = ServerProcess(tmp_path / "data", workers=1).start()
    try:
        d = browser
        el = open_page(d, srv)
        upload_clip(el, clip_path)
        click_at = clip_clicker(d, el, clip)
        W, H = clip.size

        el("joint-root").click()
        click_at(*clip.point(0, "root"))
        corners = {"l_wrist": (1.0, 1.0), "r_wrist": (W - 1.0, 1.0), "l_ankle": (1.0, H - 1.0),
                   "r_ankle": (W - 1.0, H - 1.0)}
        for name, xy in corners.items():  # lost at once: under 60% of the cue stays valid
            el(f"joint-{name}").click()
            click_at(*xy)
        el("text").send_keys("a person does jumping jacks")
        el("submit").click()
        wait_for(lambda: el("status").get_attribute("data-status") in ("done", "failed"), timeout=120, what="the job")
        assert el("status").get_attribute("data-status") == "failed", el("message").text
        msg = el("message").text
        assert "of the cue is valid" in msg and "would help at frame" in msg, msg
        failed = srv.json("GET", f"/jobs/{el('job-id').text}")[1]
        frep = failed["result"]["extract"]["report"]  # the failed job keeps its honesty report
        assert frep["cue_valid_share"] < 0.6 and frep["suggest_keyframes"], frep
        lost = {j for j, v in frep["lost_spans"].items() if v}
        assert lost == set(corners), frep["lost_spans"]
        assert "result.bvh" not in failed["files"]
        wait_for(lambda: el("lost-bar").is_displayed(), what="the lost spans from the report")
        spans = d.find_elements(By.CSS_SELECTOR, "#lost-bar .lost-span:not(.weak)")
        joints = {s.get_attribute("data-joint") for s in spans}
        assert joints == lost, joints  # every lost joint, not only the three the message names
        for s in spans:
            assert int(s.get_attribute("data-first")) <= 1 and int(s.get_attribute("data-last")) == 39
        sugg = d.find_elements(By.CSS_SELECTOR, "#lost-list .suggest-go")
        assert sugg, el("lost-list").text
        sugg[0].click()
        wait_for(lambda: el("frame-number").text == sugg[0].text, what="the seek to the suggested frame")

        el("allow-sparse").click()
        before = el("job-id").text
        el("rerun").click()
        wait_for(lambda: el("job-id").text not in ("", "–", before), what="a new job id")
        new_id = el("job-id").text
        final = wait_for(lambda: srv.json("GET", f"/jobs/{new_id}")[1]["status"] in ("done", "failed")
                         and srv.json("GET", f"/jobs/{new_id}")[1]["status"], timeout=120, what="the re-run job")
        wait_for(lambda: el("status").get_attribute("data-status") == final, what="the page showing the re-run's state")
        job = srv.json("GET", f"/jobs/{new_id}")[1]
        assert job["options"].get("allow_sparse") is True
        if final == "failed" and not CUE_MODEL.is_file() and not os.environ.get("CI"):
            pytest.skip("the cue adapter is not exported yet")
        assert final == "done", el("message").text
        rep = job["result"]["extract"]["report"]
        assert rep["cue_valid_share"] < 0.6
        wait_for(lambda: {s.get_attribute("data-joint") for s in d.find_elements(
            By.CSS_SELECTOR, "#lost-bar .lost-span:not(.weak)")} == {j for j, v in rep["lost_spans"].items() if v},
            what="the done job's spans")
        assert d.find_elements(By.CSS_SELECTOR, "#lost-bar .lost-span.weak")  # the weak cue is marked too
    finally:
        srv.stop()
