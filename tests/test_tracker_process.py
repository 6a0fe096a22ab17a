"""The tracker in its own process gives what the tracker gives in this one, and fails clearly."""

import numpy as np
import pytest

from pipeline.mocap.synth import synthesize
from pipeline.models.bundle import train_model
from pipeline.stream.tracker_process import ProcessTracker, TrackerProcessError
from pipeline.vision.apf import AnnealedParticleFilter
from pipeline.vision.camera import Camera
from pipeline.vision.render import project_silhouette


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
    settings = dict(stature=1.75, n_layers=2, n_particles=32, random_state=3)
    local = AnnealedParticleFilter(bundle.pca_a, bundle.hmm, camera, **settings)
    with ProcessTracker(bundle.pca_a, bundle.hmm, camera, **settings) as remote:
        for silhouette in silhouettes:
            a, b = local.step(silhouette), remote.step(silhouette)
            assert np.array_equal(np.isnan(a.pose), np.isnan(b.pose))
            assert np.allclose(a.pose, b.pose, equal_nan=True)
            assert a.confidence == pytest.approx(b.confidence)
            assert (None if a.state < 0 else a.state) == b.state


def test_bad_settings_and_inputs_are_reported(setup):
    bundle, camera, silhouettes = setup
    with pytest.raises(TrackerProcessError, match="n_particles"):
        ProcessTracker(bundle.pca_a, bundle.hmm, camera, n_particles=1)
    with ProcessTracker(bundle.pca_a, bundle.hmm, camera, n_layers=1, n_particles=16) as remote:
        with pytest.raises(ValueError, match="silhouette"):
            remote.step(np.zeros((10, 10), bool))
        remote.step(silhouettes[0])  # still usable


def test_close_ends_the_process(setup):
    bundle, camera, _ = setup
    remote = ProcessTracker(bundle.pca_a, bundle.hmm, camera, n_layers=1, n_particles=16)
    process = remote._process
    remote.close()
    assert not process.is_alive()
