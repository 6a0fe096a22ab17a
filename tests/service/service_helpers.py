"""Helpers of the service tests: a real server as a subprocess, rendered media, bounded waits and stream readers.

Every wait is bounded (:func:`wait_until`, :func:`collect_stream`), so a broken server fails the
tests instead of hanging them.
"""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import httpx
import msgpack
import numpy as np
import websockets

REPO = Path(__file__).resolve().parents[2]

#: Tracker settings for test jobs: small, so a 45-frame clip runs in seconds on 2 cores.
FAST = {"layers": "2", "particles": "32", "lag": "5"}

#: The API key of the ``guarded`` server.
API_KEY = "s3cret-key"

#: Environment of the shared server.
SERVER_ENV = {
    "VFRIEND_MAX_UPLOAD_MB": "1",
    "VFRIEND_MAX_DURATION_S": "20",
    "VFRIEND_MAX_WIDTH": "640",
    "VFRIEND_MAX_HEIGHT": "480",
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(check, timeout: float, interval: float = 0.1, what: str = "condition"):
    """Call ``check()`` until it returns something truthy (returned), at most ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        value = check()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what} (last: {value!r})")
        time.sleep(interval)


class Process:
    """A subprocess of a test with its log file (``process``, ``log_path`` set by the subclass)."""

    process: subprocess.Popen | None = None
    log_path: Path

    def log_tail(self, lines: int = 40) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""

    def kill(self) -> None:
        """SIGKILL: it gets no chance to tidy up (a crash)."""
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait(timeout=10)

    def stop(self, timeout: float = 20) -> None:
        """SIGTERM, then SIGKILL after ``timeout`` seconds."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.kill()


class Server(Process):
    """``python -m service.cli serve`` on a free loopback port, as a subprocess.

    Parameters
    ----------
    data_dir : its ``--data-dir``.
    env : extra environment variables (``VFRIEND_*``).
    concurrency : its ``--concurrency``.
    args : further arguments (e.g. ``["--redis", URL, "--workers", "0"]``).
    name : names its log file (several servers may share a data dir).
    """

    def __init__(self, data_dir: Path, env: dict | None = None, concurrency: int = 1, args: list[str] | None = None,
                 name: str = "server"):
        self.data_dir = Path(data_dir)
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.concurrency = concurrency
        self.args = list(args or [])
        self.process: subprocess.Popen | None = None
        self.port = None
        self.log_path = self.data_dir.parent / f"{self.data_dir.name}-{name}.log"

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def ws(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    def start(self, timeout: float = 60.0) -> "Server":
        self.port = free_port()
        log = open(self.log_path, "ab")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "serve", "--host", "127.0.0.1", "--port", str(self.port),
             "--data-dir", str(self.data_dir), "--concurrency", str(self.concurrency), *self.args],
            cwd=REPO, env=self.env, stdout=log, stderr=subprocess.STDOUT,
        )
        log.close()

        def healthy():
            if self.process.poll() is not None:
                raise AssertionError(f"the server exited with {self.process.returncode}:\n{self.log_tail()}")
            try:
                return httpx.get(f"{self.url}/healthz", timeout=2).status_code == 200
            except httpx.HTTPError:
                return False

        wait_until(healthy, timeout, interval=0.2, what="the server to answer /healthz")
        return self

    def client(self, **kwargs) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=30, **kwargs)


# --- media -----------------------------------------------------------------------------------
@dataclass
class Media:
    clip: Path  # 45 frames, 160x120, 15 fps: person A of a held-out handshake take
    clip_frames: int
    long_clip: Path  # 150 frames of the same, for jobs that must still be running when interrupted
    background: np.ndarray  # (120, 160, 3) the clean room behind the clips
    frames: np.ndarray  # (45, 120, 160, 3) the clip's frames (for live mode)
    text_file: Path  # a text file named .mp4
    truncated: Path  # the clip, cut in half
    truncated_webm: Path  # the clip as WebM, cut at 60%
    empty: Path  # 0 bytes
    zero_frames: Path  # a container with no frames
    too_long: Path  # 21 s (2 fps) of a still image: over the shared server's 20 s limit
    too_large: Path  # 656x496: over the shared server's 640x480 limit
    big: Path  # 1.2 MB of random bytes named .mp4: over the 1 MB upload limit
    npz: Path  # two native push takes (vfriend data synth)
    garbage_npz: Path  # not a zip file at all


def write_video(path: Path, frames, fps: float) -> Path:
    from pipeline.vision.video import VideoWriter

    frames = list(frames)
    with VideoWriter(path, fps, (frames[0].shape[1], frames[0].shape[0])) as writer:
        for frame in frames:
            writer.write(frame)
    return path


def render_clip(action: str, frames: int, fps: float, seed: int, size=(160, 120)):
    from pipeline.mocap.synth import synthesize
    from pipeline.vision import render
    from pipeline.vision.camera import Camera
    from pipeline.vision.scene import procedural_room

    take = synthesize(action, takes=1, seed=seed, frames=frames, fps=fps)[0]
    positions, _ = render.centre_on_floor(take.a.positions)
    camera = Camera.default(*size)
    background = procedural_room(camera, seed=seed)
    images = np.stack([f for f, _ in render.render_frames(positions, camera, background, seed=seed, fps=fps)])
    return images, background


# --- helpers ------------------------------------------------------------------------------------
def upload(client: httpx.Client, path: Path, model: str = "synth-handshake", filename: str | None = None,
           content_type: str = "video/mp4", **options) -> httpx.Response:
    """POST /v1/jobs with the file at ``path`` and the form fields (FAST tracker settings unless given)."""
    fields = {"model": model, **FAST, **{k: str(v) for k, v in options.items()}}
    with open(path, "rb") as f:
        return client.post("/v1/jobs", data=fields, files={"video": (filename or path.name, f, content_type)})


def wait_job(client: httpx.Client, job_id: str, states=("done", "failed", "cancelled", "interrupted"),
             timeout: float = 120.0) -> dict:
    """Poll GET /v1/jobs/{id} until its state is one of ``states``; returns the job."""
    def check():
        job = client.get(f"/v1/jobs/{job_id}").json()
        return job if job["state"] in states else None

    return wait_until(check, timeout, interval=0.2, what=f"job {job_id} to reach {states}")


def wait_model(client: httpx.Client, model_id: str, timeout: float = 120.0) -> dict:
    def check():
        model = client.get(f"/v1/models/{model_id}").json()
        return model if model["state"] != "training" else None

    return wait_until(check, timeout, interval=0.3, what=f"model {model_id} to finish training")


async def collect_stream(url: str, timeout: float = 120.0, max_messages: int = 10_000, read_delay: float = 0.0,
                         stop_after: int | None = None, **connect) -> list[dict]:
    """Read a job's WebSocket stream to its end (or ``stop_after`` messages): the decoded messages."""
    messages: list[dict] = []

    async def read():
        async with websockets.connect(url, max_size=2**24, **connect) as ws:
            while len(messages) < max_messages:
                try:
                    data = await ws.recv()
                except websockets.ConnectionClosedOK:
                    return
                messages.append(msgpack.unpackb(data, raw=False))
                if messages[-1].get("type") == "summary" or (stop_after is not None and len(messages) >= stop_after):
                    return
                if read_delay:
                    await asyncio.sleep(read_delay)

    await asyncio.wait_for(read(), timeout)
    return messages


def frames_of(messages: list[dict]) -> list[int]:
    return [m["frame"] for m in messages if m.get("type") == "frame"]
