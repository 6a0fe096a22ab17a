"""The tracker in its own process gives what the tracker gives in this one, and fails clearly."""

import itertools
import signal
import subprocess
import sys

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.mocap.synth import synthesize
from pipeline.models.bundle import train_model
from pipeline.stream.tracker_process import ProcessTracker, TrackerProcessError
from pipeline.vision.apf import AnnealedParticleFilter
from pipeline.vision.camera import Camera
from pipeline.vision.facing import Facing
from pipeline.vision.render import project_silhouette
from pipeline.vision.tracker_settings import TrackerSettings

TINY = TrackerSettings(n_layers=1, n_particles=16)


@pytest.fixture(scope="module")
def setup():
    bundle = train_model(synthesize("handshake", takes=2, seed=0, frames=60), n_states=4, seed=0)
    camera = Camera.default(160, 120)
    take = synthesize("handshake", takes=1, seed=5, frames=8)[0]
    silhouettes = [project_silhouette(pose, camera) for pose in take.a.positions]
    silhouettes.insert(3, np.zeros_like(silhouettes[0]))  # nobody in view for one frame
    return bundle, camera, silhouettes


def test_same_results_as_in_process(setup):
    bundle, camera, silhouettes = setup
    settings = TrackerSettings(n_layers=2, n_particles=32)
    local = AnnealedParticleFilter(bundle.pca_a, bundle.hmm, camera, 1.75, settings, random_state=3)
    with ProcessTracker(bundle.pca_a, bundle.hmm, camera, 1.75, settings, random_state=3) as remote:
        for silhouette in silhouettes:
            a, b = local.step(silhouette), remote.step(silhouette)
            assert np.array_equal(np.isnan(a.pose), np.isnan(b.pose))
            assert np.allclose(a.pose, b.pose, equal_nan=True)
            assert a.confidence == pytest.approx(b.confidence)
            assert (None if a.state < 0 else a.state) == b.state


def test_bad_settings_and_inputs_are_reported(setup):
    bundle, camera, silhouettes = setup
    with pytest.raises(InputError, match="n_particles"):  # settings are checked before any process starts
        ProcessTracker(bundle.pca_a, bundle.hmm, camera, settings=TrackerSettings(n_particles=1))
    with pytest.raises(TrackerProcessError, match="stature"):  # what the child finds wrong is reported
        ProcessTracker(bundle.pca_a, bundle.hmm, camera, stature=-1.0)
    with ProcessTracker(bundle.pca_a, bundle.hmm, camera, settings=TINY) as remote:
        with pytest.raises(ValueError, match="silhouette"):
            remote.step(np.zeros((10, 10), bool))
        remote.step(silhouettes[0])  # still usable


def test_close_ends_the_process(setup):
    bundle, camera, _ = setup
    remote = ProcessTracker(bundle.pca_a, bundle.hmm, camera, settings=TINY)
    process = remote._process
    remote.close()
    assert not process.is_alive()


def test_the_same_with_the_facing_cue(setup):
    bundle, camera, silhouettes = setup
    local = AnnealedParticleFilter(bundle.pca_a, bundle.hmm, camera, 1.75, TINY, random_state=3)
    with ProcessTracker(bundle.pca_a, bundle.hmm, camera, 1.75, TINY, random_state=3) as remote:
        for facing, silhouette in zip(itertools.cycle(Facing), silhouettes):
            assert np.allclose(local.step(silhouette, facing).pose, remote.step(silhouette, facing).pose, equal_nan=True)


CHILD_OF_A_KILLED_PARENT = """
import sys, time
import numpy as np
from pipeline.mocap.synth import synthesize
from pipeline.models.bundle import train_model
from pipeline.stream.tracker_process import ProcessTracker
from pipeline.vision.camera import Camera
from pipeline.vision.tracker_settings import TrackerSettings
bundle = train_model(synthesize("handshake", takes=2, seed=0, frames=40), n_states=3, seed=0)
tracker = ProcessTracker(bundle.pca_a, bundle.hmm, Camera.default(80, 60), settings=TrackerSettings(n_layers=1, n_particles=16))
# A frame sent and its answer left unread, as when a server dies mid-frame: the dying parent's
# socket still holds data, so the tracker process sees its connection reset, not just closed.
tracker._connection.send_bytes(bytes([0]) + np.packbits(np.zeros((60, 80), bool)).tobytes())
time.sleep(1.0)
print("ready", flush=True)
time.sleep(60)
"""


def test_a_killed_parent_leaves_no_traceback_from_its_tracker_process(tmp_path):
    """SIGKILL the parent: the tracker process sees its connection end or reset and leaves quietly."""
    parent = subprocess.Popen([sys.executable, "-c", CHILD_OF_A_KILLED_PARENT], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    try:
        assert parent.stdout.readline().strip() == "ready"
        parent.send_signal(signal.SIGKILL)
        _, errors = parent.communicate(timeout=30)  # returns once the tracker process has closed the pipe too
    finally:
        if parent.poll() is None:
            parent.kill()
    assert "Traceback" not in errors, errors
