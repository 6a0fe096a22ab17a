"""Action classifier: labels held-out two-person takes, and listens to B, not only to A."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.evaluation.classifier import ActionClassifier
from pipeline.mocap.synth import ACTIONS, synthesize


@pytest.fixture(scope="module")
def train():
    return [t for action in ACTIONS for t in synthesize(action, takes=4, seed=0, frames=90)]


@pytest.fixture(scope="module")
def held_out():
    return [t for action in ACTIONS for t in synthesize(action, takes=2, seed=11, frames=90)]


@pytest.fixture(scope="module")
def classifier(train):
    return ActionClassifier(random_state=0).fit(train)


def test_labels_held_out_synthesised_takes(classifier, held_out):
    predicted = classifier.predict_interactions(held_out)
    correct = sum(p == t.label for p, t in zip(predicted, held_out))
    assert correct >= 5, list(zip(predicted, [t.label for t in held_out]))
    assert classifier.classes_ == sorted(ACTIONS)


def test_a_partner_from_another_action_lowers_the_score(classifier, held_out):
    """Same A, B swapped for a B of another action: the true action's score drops."""
    drops = []
    for take in held_out:
        other = next(t for t in held_out if t.label != take.label)
        n = min(take.frames, other.frames)
        real = classifier.scores(take.a.positions[:n], take.b.positions[:n])[take.label]
        swapped = classifier.scores(take.a.positions[:n], other.b.positions[:n])[take.label]
        drops.append(real - swapped)
    assert min(drops) > 0, drops


def test_features_are_half_b(classifier, held_out):
    take = held_out[0]
    raw = classifier.raw_features(take.a.positions, take.b.positions, take.fps)
    moved = take.b.positions.copy()
    moved[:, :, 1] += 0.1  # B raised 10 cm: only B's columns change
    changed = np.any(raw != classifier.raw_features(take.a.positions, moved, take.fps), axis=0)
    n = len(classifier.arm_joints_) * 3
    assert not changed[:n].any() and changed[n:2 * n].any() and not changed[2 * n:3 * n].any()


def test_needs_two_actions(train):
    with pytest.raises(InputError, match="two actions"):
        ActionClassifier().fit([t for t in train if t.label == "push"])


def test_rejects_mismatched_pairs(classifier, held_out):
    take = held_out[0]
    with pytest.raises(InputError, match="frames"):
        classifier.predict(take.a.positions, take.b.positions[:-3])
    with pytest.raises(InputError, match="shape"):
        classifier.predict(take.a.positions[:, :8], take.b.positions[:, :8])


@pytest.mark.slow
@pytest.mark.needs_shared_data
def test_labels_held_out_real_pairs(shared_data):
    """hhi-butepage: trained on pairs 1-3 (four actions), tested on the unseen pair 4."""
    from pipeline.mocap.sources import load_interactions_from

    folder = shared_data / "hhi-butepage"
    train = load_interactions_from([str(folder)], pairs=[1, 2, 3])
    test = load_interactions_from([str(folder)], pairs=[4])
    classifier = ActionClassifier(random_state=0).fit(train)
    predicted = classifier.predict_interactions(test)
    # Chance is 2 of 8; trained on three pairs of people it names 5 (docs/models.md).
    assert sum(p == t.label for p, t in zip(predicted, test)) >= 5, list(zip(predicted, [t.label for t in test]))
    # With B of another action (every pair of takes, cut to length) it names A's action far
    # less often: it listens to B, not only to A.
    fooled = swaps = 0
    for take in test:
        for other in (t for t in test if t.label != take.label):
            n = min(take.frames, other.frames)
            fooled += classifier.predict(take.a.positions[:n], other.b.positions[:n]) == take.label
            swaps += 1
    assert fooled <= swaps // 4
