"""Fixtures of the service tests: real servers (``vfriend serve`` subprocesses on loopback) and real media.

- ``media`` (session): short clips rendered once per session from the synthesiser (160×120,
  15 fps), every kind of bad upload, and motion files for model uploads.
- ``shared`` / ``server`` (session): one server with the built-in models trained, small limits
  (:data:`service_helpers.SERVER_ENV`) and two job workers, shared by most tests.
- ``seeded_dir``: a fresh data dir with copies of the built-in model files, for short-lived
  servers (restart and auth tests) that must start ready.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
import pytest
from service_helpers import API_KEY, REPO, SERVER_ENV, Media, Server, render_clip, wait_until, write_video

from pipeline.vision.video import VideoWriter


@pytest.fixture(scope="session")
def media(tmp_path_factory) -> Media:
    root = tmp_path_factory.mktemp("media")
    frames, background = render_clip("handshake", 45, 15.0, seed=1000)
    clip = write_video(root / "clip.mp4", frames, 15.0)
    long_frames, _ = render_clip("handshake", 150, 15.0, seed=1001)
    long_clip = write_video(root / "long.mp4", long_frames, 15.0)

    text_file = root / "notes.mp4"
    text_file.write_text("this is a text file, not a video\n" * 20)
    data = clip.read_bytes()
    truncated = root / "truncated.mp4"
    truncated.write_bytes(data[: len(data) // 2])
    webm = write_video(root / "clip.webm", frames, 15.0).read_bytes()
    truncated_webm = root / "truncated.webm"
    truncated_webm.write_bytes(webm[: int(len(webm) * 0.6)])
    empty = root / "empty.mp4"
    empty.write_bytes(b"")
    zero_frames = root / "zero.mp4"
    VideoWriter(zero_frames, 15.0, (160, 120)).close()
    still = np.full((48, 64, 3), 128, np.uint8)
    too_long = write_video(root / "too-long.mp4", [still] * 42, 2.0)
    too_large = write_video(root / "too-large.mp4", [np.full((496, 656, 3), 90, np.uint8)] * 3, 15.0)
    big = root / "big.mp4"
    big.write_bytes(np.random.default_rng(0).integers(0, 256, int(1.2 * 2**20), dtype=np.uint8).tobytes())

    npz = root / "push-takes.npz"
    subprocess.run([sys.executable, "-m", "service.cli", "data", "synth", "--action", "push", "--takes", "2",
                    "--frames", "90", "--seed", "5", "--out", str(npz)], cwd=REPO, check=True, capture_output=True)
    garbage_npz = root / "garbage.npz"
    garbage_npz.write_bytes(b"PK\x03\x04 definitely not a valid zip archive" * 10)
    return Media(clip=clip, clip_frames=len(frames), long_clip=long_clip, background=background, frames=frames,
                 text_file=text_file, truncated=truncated, truncated_webm=truncated_webm, empty=empty, zero_frames=zero_frames, too_long=too_long,
                 too_large=too_large, big=big, npz=npz, garbage_npz=garbage_npz)


# --- the shared server -------------------------------------------------------------------------
@dataclass
class Shared:
    server: Server
    first_readyz: int  # the status /readyz answered right after start (models still training)
    readyz_history: list


@pytest.fixture(scope="session")
def shared(tmp_path_factory) -> Shared:
    server = Server(tmp_path_factory.mktemp("shared") / "data", env=SERVER_ENV, concurrency=2).start()
    history = []

    def ready():
        status = httpx.get(f"{server.url}/readyz", timeout=5).status_code
        history.append(status)
        return status == 200

    try:
        wait_until(ready, timeout=240, interval=0.5, what="the built-in models")
        yield Shared(server=server, first_readyz=history[0], readyz_history=history)
    finally:
        server.stop()


@pytest.fixture(scope="session")
def server(shared) -> Server:
    return shared.server


@pytest.fixture()
def client(server):
    with server.client() as c:
        yield c


@pytest.fixture(scope="session")
def guarded(tmp_path_factory) -> Server:
    """A server with auth on (``VFRIEND_API_KEY`` = :data:`service_helpers.API_KEY`) and no built-in models."""
    server = Server(tmp_path_factory.mktemp("guarded") / "data", env={"VFRIEND_API_KEY": API_KEY, "VFRIEND_BUILTIN_MODELS": ""})
    server.start()
    yield server
    server.stop()


@pytest.fixture()
def seeded_dir(tmp_path, server) -> Path:
    """A fresh data dir holding copies of the shared server's built-in model files (so a server starts ready)."""
    data = tmp_path / "data"
    (data / "models").mkdir(parents=True)
    for path in (server.data_dir / "models").glob("synth-*"):
        shutil.copy2(path, data / "models" / path.name)
    return data


