"""The viewer page in a real browser (Debian's Chromium driven by Playwright) against the real server.

Needs Debian's ``chromium`` on the PATH (``.ci/run`` installs the package; elsewhere
``apt-get install chromium``) and the ``playwright`` Python package of the dev extra — never a
browser that Playwright downloads itself. Screenshots go to ``$VFRIEND_SCREENSHOTS`` (default:
the test's temporary folder).
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from needs import dev_module, program

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """``vfriend serve`` on a loopback port with its built-in models ready."""
    data_dir = tmp_path_factory.mktemp("web-data")
    port = _free_port()
    log = open(data_dir.parent / "web-server.log", "wb")
    process = subprocess.Popen(
        [sys.executable, "-m", "service.cli", "serve", "--host", "127.0.0.1", "--port", str(port), "--data-dir", str(data_dir)],
        stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 300
        while True:
            try:
                if httpx.get(f"{url}/readyz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if process.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"server did not become ready; log: {(data_dir.parent / 'web-server.log').read_text()[-2000:]}")
            time.sleep(0.5)
        yield url
    finally:
        process.terminate()
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
        log.close()


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    """A short rendered clip of a synthesised person A, 160×120."""
    from pipeline.mocap.synth import synthesize
    from pipeline.vision.camera import Camera
    from pipeline.vision.render import render_actor
    from pipeline.vision.video import VideoWriter

    path = tmp_path_factory.mktemp("web-video") / "person.mp4"
    take = synthesize("handshake", takes=1, seed=7, frames=45)[0]
    clip = render_actor(take.a.positions, Camera.default(160, 120), seed=7)
    with VideoWriter(path, 30.0, (160, 120)) as writer:
        for frame in clip.frames:
            writer.write(frame)
    return path


@pytest.fixture(scope="module")
def browser():
    chromium = program("chromium", "Debian's package: apt-get install chromium")
    playwright = dev_module("playwright.sync_api")
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=chromium, headless=True,
            args=["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--autoplay-policy=no-user-gesture-required",
                  # a synthetic webcam (a moving test pattern) for the live mode, no permission prompt
                  "--use-fake-device-for-media-stream", "--use-fake-ui-for-media-stream"],
        )
        yield browser
        browser.close()


@pytest.fixture
def screenshots(tmp_path) -> Path:
    folder = Path(os.environ.get("VFRIEND_SCREENSHOTS", tmp_path))
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def test_javascript_body_matches_the_python_body():
    """The page draws the same 16 segments as pipeline/skeleton.py."""
    from pipeline import skeleton

    source = (Path(__file__).parents[1] / "service" / "static" / "view3d.js").read_text()
    table = re.search(r"SEGMENTS = \[(.*?)\];", source, re.S).group(1)
    rows = [tuple(float(v) for v in row.split(",")) for row in re.findall(r"\[([^\[\]]+)\]", table)]
    assert [(int(a), int(b)) for a, b, _ in rows] == [(s.start, s.end) for s in skeleton.SEGMENTS]
    for (_, _, radius), segment in zip(rows, skeleton.SEGMENTS):
        assert radius == pytest.approx((segment.radius_start + segment.radius_end) / 2, abs=1e-3)


def test_upload_watch_the_stream_and_play_the_result(server, video, browser, screenshots):
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    errors = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(server)
    page.wait_for_function("document.querySelectorAll('#model option').length >= 3", timeout=20_000)
    assert "handshake" in page.inner_text("#model")
    before = page.evaluate("window.vfView.drawCount")
    first_pixels = page.evaluate("document.getElementById('view3d').toDataURL()")

    page.set_input_files("#video-file", str(video))
    page.click("#job-options summary")
    page.fill("#lag", "6")
    page.check("#estimate-size")
    page.click("#start")
    # stream frames are drawn as they arrive: the 3D view redraws and its pixels change
    page.wait_for_function(f"window.vfView.drawCount > {before} + 5", timeout=60_000)
    page.wait_for_function("document.getElementById('frame-label').textContent.startsWith('frame')", timeout=60_000)
    assert page.evaluate("document.getElementById('view3d').toDataURL()") != first_pixels
    page.screenshot(path=str(screenshots / "viewer-streaming.png"))

    # when done, the composited WebM plays in the <video> element
    page.wait_for_selector("#result:not([hidden])", timeout=120_000)
    page.wait_for_function("document.getElementById('video').readyState >= 2", timeout=30_000)
    page.evaluate("document.getElementById('video').play()")
    page.wait_for_function("document.getElementById('video').currentTime > 0.2", timeout=30_000)
    assert "Done" in page.inner_text("#message")
    links = page.eval_on_selector_all("#downloads a", "as => as.map(a => a.getAttribute('href'))")
    assert any("format=webm" in h for h in links) and any(h.endswith("/poses") for h in links)
    stage_rows = page.eval_on_selector_all("#stages tbody tr", "rows => rows.map(r => r.cells[0].textContent)")
    assert {"tracker", "trellis", "render"} <= set(stage_rows)
    page.screenshot(path=str(screenshots / "viewer-done.png"))
    # the job ran with the options chosen on the page
    newest = httpx.get(f"{server}/v1/jobs", params={"limit": 1}, timeout=10).json()["jobs"][0]
    assert newest["options"]["lag"] == 6 and newest["options"]["estimate_size"] is True

    # orbiting with the mouse redraws the view from elsewhere
    box = page.locator("#view3d").bounding_box()
    drawn = page.evaluate("window.vfView.drawCount")
    page.mouse.move(box["x"] + 100, box["y"] + 100)
    page.mouse.down()
    page.mouse.move(box["x"] + 220, box["y"] + 130, steps=5)
    page.mouse.up()
    assert page.evaluate("window.vfView.drawCount") > drawn
    assert page.evaluate("window.vfView.azimuth") != 0
    assert not errors, errors
    page.close()


def test_a_rejected_upload_shows_the_service_message(server, browser, tmp_path, screenshots):
    fake = tmp_path / "notes.mp4"
    fake.write_text("these are notes, not a video\n" * 20)
    page = browser.new_page()
    page.goto(server)
    page.wait_for_function("document.querySelectorAll('#model option').length >= 3", timeout=20_000)
    page.set_input_files("#video-file", str(fake))
    page.click("#start")
    page.wait_for_function("document.getElementById('message').classList.contains('error')", timeout=20_000)
    message = page.inner_text("#message")
    assert "rejected" in message and "video" in message
    page.screenshot(path=str(screenshots / "viewer-rejected.png"))
    page.close()


def _live_label(text: str) -> tuple[int, int]:
    """The frame number and the dropped count of the live mode's frame label."""
    match = re.fullmatch(r"live frame (\d+): (?:tracking|no one in view) \(dropped (\d+)\)", text)
    assert match, text
    return int(match[1]), int(match[2])


def test_live_mode_sends_webcam_frames_and_gets_answers(server, browser, screenshots):
    page = browser.new_page()
    errors = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(server)
    page.wait_for_function("document.querySelectorAll('#model option').length >= 3", timeout=20_000)
    page.click("#live-toggle")
    # The server answers every frame it processes, in order: first while it learns the background
    # (the first 15 frames), then through the tracker and the trellis, counting what it dropped.
    label = "document.getElementById('frame-label').textContent"
    page.wait_for_function(f"{label}.startsWith('live frame')", timeout=60_000)
    assert page.inner_text("#frame-label").endswith(": learning the background (dropped 0)")
    answered = r"/^live frame (\d+): (tracking|no one in view) \(dropped (\d+)\)$/"
    page.wait_for_function(f"{answered}.test({label})", timeout=60_000)
    first = _live_label(page.inner_text("#frame-label"))
    page.wait_for_function(f"{answered}.test({label}) && {label} !== {page.inner_text('#frame-label')!r}", timeout=30_000)
    later = _live_label(page.inner_text("#frame-label"))
    assert first[0] >= 14 and later[0] > first[0] and later[1] >= first[1] >= 0
    page.screenshot(path=str(screenshots / "viewer-live.png"))
    page.click("#live-toggle")  # stop
    assert not errors, errors
    page.close()
