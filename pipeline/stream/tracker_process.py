"""The annealed particle filter in a process of its own.

The tracker is the pipeline's heaviest stage and runs many small numpy operations, so on
threads it competes with the other stages for the GIL. In its own process it has a core to
itself while background subtraction, rendering and encoding share the other.

Messages are plain bytes (no pickle): the tracker's models travel once as an ``.npz``
(:meth:`PCA.to_arrays`, :meth:`GaussianHMM.to_arrays`, loaded with ``allow_pickle=False``)
with a JSON header; each frame sends a bit-packed silhouette and gets back one float64 vector
(pose, root, heading, state, confidence).
"""

from __future__ import annotations

import io
import json
import multiprocessing
import struct
from dataclasses import asdict

import numpy as np

from ..models.hmm import GaussianHMM
from ..models.pca import PCA
from ..skeleton import N_JOINTS
from ..vision.apf import AnnealedParticleFilter
from ..vision.camera import Camera
from ..vision.facing import Facing
from ..vision.tracker_settings import TrackerSettings

_RESULT_SIZE = N_JOINTS * 3 + 2 + 3  # pose, root, heading, state, confidence


class TrackerProcessError(RuntimeError):
    """The tracker process failed; the message is its error."""


def _encode_setup(pca, hmm, camera: Camera, stature: float, settings: TrackerSettings, random_state) -> bytes:
    arrays = {**pca.to_arrays("pca"), **hmm.to_arrays("hmm")}
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    header = json.dumps({"camera": camera.to_dict(), "stature": stature, "settings": asdict(settings),
                         "random_state": random_state}).encode()
    return struct.pack("<I", len(header)) + header + buffer.getvalue()


def _decode_setup(message: bytes):
    (length,) = struct.unpack("<I", message[:4])
    header = json.loads(message[4:4 + length])
    with np.load(io.BytesIO(message[4 + length:]), allow_pickle=False) as data:
        arrays = {key: data[key] for key in data.files}
    return (PCA.from_arrays(arrays, "pca"), GaussianHMM.from_arrays(arrays, "hmm"), Camera.from_dict(header["camera"]),
            header["stature"], TrackerSettings(**header["settings"]), header["random_state"])


def _result_vector(result) -> np.ndarray:
    vector = np.full(_RESULT_SIZE, np.nan)
    vector[: N_JOINTS * 3] = np.asarray(result.pose, float).reshape(-1)
    vector[N_JOINTS * 3: N_JOINTS * 3 + 2] = np.asarray(result.root, float)
    vector[-3] = float(result.heading)
    vector[-2] = -1 if result.state is None else int(result.state)
    vector[-1] = float(result.confidence)
    return vector


def _serve(connection) -> None:
    """The child's loop: set-up message, then one frame in (a byte of the frame's
    :class:`~pipeline.vision.facing.Facing`, then the silhouette's packed bits), one result
    out, until b""."""
    try:
        pca, hmm, camera, stature, settings, random_state = _decode_setup(connection.recv_bytes())
        tracker = AnnealedParticleFilter(pca, hmm, camera, stature, settings, random_state)
        shape = (camera.height, camera.width)
        connection.send_bytes(b"ready")
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises it
        connection.send_bytes(b"E" + f"{type(exc).__name__}: {exc}".encode())
        return
    while True:
        try:
            message = connection.recv_bytes()
        except (EOFError, OSError):  # the parent is gone (ended, or killed: connection reset)
            return
        if not message:
            return
        try:
            facing = Facing(message[0])
            bits = np.frombuffer(message, np.uint8, offset=1)
            silhouette = np.unpackbits(bits, count=shape[0] * shape[1]).reshape(shape).astype(bool)
            reply = b"R" + _result_vector(tracker.step(silhouette, facing)).tobytes()
        except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises it
            reply = b"E" + f"{type(exc).__name__}: {exc}".encode()
        try:
            connection.send_bytes(reply)
        except OSError:  # the parent is gone
            return


class TrackResultView:
    """What the parent gets back for a frame (the fields of :class:`pipeline.vision.apf.TrackResult`)."""

    __slots__ = ("pose", "root", "heading", "state", "confidence")

    def __init__(self, vector: np.ndarray):
        self.pose = vector[: N_JOINTS * 3].reshape(N_JOINTS, 3)
        self.root = vector[N_JOINTS * 3: N_JOINTS * 3 + 2]
        self.heading = float(vector[-3])
        state = int(vector[-2]) if np.isfinite(vector[-2]) else -1
        self.state = None if state < 0 else state
        self.confidence = float(vector[-1])


class ProcessTracker:
    """An :class:`~pipeline.vision.apf.AnnealedParticleFilter` running in a child process.

    Same arguments as the filter (but no ``body``: the child builds the default one of
    ``stature``) and the same ``step(silhouette) -> result``; ``random_state`` a seed (an
    integer or None). Call :meth:`close` (or use it as a context manager) to end the process.
    """

    def __init__(self, pca, hmm, camera: Camera, stature: float = 1.75, settings: TrackerSettings | None = None,
                 random_state: int | None = None):
        settings = settings if settings is not None else TrackerSettings()
        context = multiprocessing.get_context("spawn")
        self._connection, child = context.Pipe()
        self._process = context.Process(target=_serve, args=(child,), name="vf-tracker", daemon=True)
        self._process.start()
        child.close()
        self._shape = (camera.height, camera.width)
        self._connection.send_bytes(_encode_setup(pca, hmm, camera, stature, settings, random_state))
        reply = self._receive()
        if reply != b"ready":
            raise TrackerProcessError(f"unexpected reply from the tracker process: {reply[:40]!r}")

    def _receive(self) -> bytes:
        try:
            reply = self._connection.recv_bytes()
        except (EOFError, ConnectionResetError):
            raise TrackerProcessError(f"the tracker process ended (exit code {self._process.exitcode})") from None
        if reply.startswith(b"E"):
            raise TrackerProcessError(reply[1:].decode(errors="replace"))
        return reply

    def step(self, silhouette: np.ndarray, facing: Facing = Facing.UNKNOWN) -> TrackResultView:
        silhouette = np.asarray(silhouette, bool)
        if silhouette.shape != self._shape:
            raise ValueError(f"silhouette is {silhouette.shape}, the tracker's camera is {self._shape}")
        self._connection.send_bytes(bytes([int(facing)]) + np.packbits(silhouette).tobytes())
        reply = self._receive()
        return TrackResultView(np.frombuffer(reply[1:], np.float64).copy())

    def close(self) -> None:
        if self._process.is_alive():
            try:
                self._connection.send_bytes(b"")
            except (BrokenPipeError, OSError):
                pass
            self._process.join(timeout=5)
            if self._process.is_alive():
                self._process.kill()
                self._process.join(timeout=5)
        self._connection.close()

    def __enter__(self) -> "ProcessTracker":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
