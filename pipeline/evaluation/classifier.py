"""Which action is this? A classifier of two-person sequences, in place of the paper's observers.

The paper asked ten people to name the action of each generated video. Here a classifier
trained on *real* pairs names the action of a pair ``(A, B)``; a generated friend is as
recognisable as the real partner when the classifier names ``(A, generated B)`` as often as
``(A, real B)``.

It must judge the *interaction*, not A alone (A is the same in both), so its features are the
joint motion of both people's arms — the parts that interact — in A's body frame:

- the elbows and hands (``*_elbow``, ``*_wrist``/``*_hand``; all joints for a set without them)
  of A (:func:`pipeline.body_frame.to_body_frame`) and of B in A's body frame
  (:func:`pipeline.body_frame.relative_to`), flattened, so half the features are B's;
- the velocities of those joints (m/s, central differences), which tell a waved hand from a
  held one and a shake from a bump where the poses alone overlap;
- reduced by one PCA over all training frames (at most ``max_components``) and whitened.

One Gaussian HMM per action is trained on its takes (:class:`pipeline.models.hmm.GaussianHMM`,
k-means start); a sequence gets the action whose model gives it the highest log-likelihood per
frame. The HMMs model how the pair's arms move together, so a B that does the wrong thing, or
the right thing at the wrong time, lowers the score.

Settings chosen by cross-validation on *training* data only — leave one pair out within
hhi-butepage pairs 1-3 (24 takes, two pairs of people to train on each time) and leave one
take out on the 12 synthesised takes of seed 0; never the test pair 4 or the test seeds — by
``J = accuracy with the real partner - rate of naming A's action with the B of another
action``, averaged over the two sets and over three k-means seeds: the classifier must name
the action with the real partner and refuse it when the partner does something else. Arm
poses with velocities (mean accuracy 0.71 over the settings below on pairs 1-3) beat arm poses
without velocities (0.45) and equal all joints (0.70) with a third of the features. Among
2-8 states, 4-16 components, full or diagonal covariances, J picked 8 states, diagonal, 8
components (J 0.56 in a range of 0.16-0.56; the top ten lie within 0.08, about what one
setting varies from seed to seed, so the ranking near the top is loose; see docs/models.md).
"""

from __future__ import annotations

import numpy as np

from .. import body_frame
from ..errors import InputError
from ..models.hmm import GaussianHMM
from ..models.pca import PCA
from ..motion import Interaction


class ActionClassifier:
    """Per-action Gaussian HMMs on two-person arm features; label = highest log-likelihood.

    Parameters
    ----------
    n_states : states of each action's HMM.
    covariance_type : ``"full"`` or ``"diag"``.
    max_components : most PCA components of the features (fewer where 99% of the energy needs fewer).
    n_iter : Baum–Welch iterations.
    random_state : seed of the HMMs' k-means initialisation.

    Attributes (after :meth:`fit`)
    ------------------------------
    classes_ : the action labels, sorted.
    joints_ : the joint set the classifier was trained on.
    arm_joints_ : indices of the joints whose positions and velocities are the features.
    pca_ : the :class:`PCA` of the raw features; scale_ : ``(K,)`` its components' standard deviations.
    models_ : ``{label: GaussianHMM}``.
    """

    def __init__(self, n_states: int = 8, covariance_type: str = "diag", max_components: int = 8,
                 n_iter: int = 30, random_state=0):
        self.n_states = n_states
        self.covariance_type = covariance_type
        self.max_components = max_components
        self.n_iter = n_iter
        self.random_state = random_state

    # ------------------------------------------------------------------ features

    def raw_features(self, a: np.ndarray, b: np.ndarray, fps: float) -> np.ndarray:
        """Arm positions and velocities of A and B in A's body frame: ``(T, J, 3)`` ×2 → ``(T, 12 n_arm)``."""
        a_local = body_frame.to_body_frame(a, self.joints_)[0][:, self.arm_joints_]
        b_local = body_frame.relative_to(b, a, self.joints_)[:, self.arm_joints_]
        x = np.concatenate([a_local.reshape(len(a), -1), b_local.reshape(len(b), -1)], axis=1)
        velocity = np.gradient(x, axis=0) * fps if len(x) > 1 else np.zeros_like(x)
        return np.concatenate([x, velocity], axis=1)

    def features(self, a, b, fps: float | None = None) -> np.ndarray:
        """The classifier's features of world motions ``a``, ``b`` ``(T, J, 3)`` → ``(T, K)``
        (``fps`` defaults to the training data's)."""
        self._check_fitted()
        a, b = self._check_pair(a, b)
        return self.pca_.transform(self.raw_features(a, b, fps or self.fps_)) / self.scale_

    # ------------------------------------------------------------------ training

    def fit(self, interactions: list[Interaction]) -> "ActionClassifier":
        """Train on real takes of at least two actions (all in one joint set)."""
        if not interactions:
            raise InputError("interactions", "no training takes given")
        self.joints_ = tuple(interactions[0].joints)
        for it in interactions:
            if tuple(it.joints) != self.joints_:
                raise InputError(it.name or "interactions", f"joint set {it.joints} differs from {self.joints_}")
        labels = sorted({it.label for it in interactions})
        if len(labels) < 2:
            raise InputError("interactions", f"a classifier needs takes of at least two actions, got {labels}")
        arms = [i for i, n in enumerate(self.joints_) if n.endswith(("_elbow", "_wrist", "_hand"))]
        self.arm_joints_ = np.array(arms or range(len(self.joints_)), dtype=np.intp)
        self.fps_ = float(interactions[0].fps)

        raw = [self.raw_features(it.a.positions, it.b.positions, it.fps) for it in interactions]
        self.pca_ = PCA(energy=0.99, max_components=self.max_components).fit(np.concatenate(raw))
        self.scale_ = np.sqrt(np.maximum(self.pca_.explained_variance_, 1e-12))

        self.classes_ = labels
        self.models_ = {}
        for label in labels:
            x = [self.pca_.transform(r) / self.scale_ for r, it in zip(raw, interactions) if it.label == label]
            self.models_[label] = GaussianHMM(
                n_states=min(self.n_states, sum(map(len, x))), covariance_type=self.covariance_type,
                n_iter=self.n_iter, init="kmeans", covariance_floor=1e-2, random_state=self.random_state,
            ).fit(np.concatenate(x), [len(xi) for xi in x])
        return self

    # ------------------------------------------------------------------ prediction

    def scores(self, a, b, fps: float | None = None) -> dict[str, float]:
        """``{label: log-likelihood per frame}`` of the pair ``(a, b)`` (world ``(T, J, 3)`` each)."""
        x = self.features(a, b, fps)
        return {label: model.score(x) / len(x) for label, model in self.models_.items()}

    def predict(self, a, b, fps: float | None = None) -> str:
        """The action of the pair ``(a, b)``: the label with the highest :meth:`scores`."""
        scores = self.scores(a, b, fps)
        return max(scores, key=scores.get)

    def predict_interactions(self, interactions: list[Interaction]) -> list[str]:
        """:meth:`predict` of each take's ``(a, b)``."""
        return [self.predict(it.a.positions, it.b.positions, it.fps) for it in interactions]

    # ------------------------------------------------------------------ checks

    def _check_fitted(self) -> None:
        if not hasattr(self, "scale_"):
            raise RuntimeError("ActionClassifier is not fitted: call fit(interactions) first")

    def _check_pair(self, a, b):
        a, b = np.asarray(a, float), np.asarray(b, float)
        expected = (len(self.joints_), 3)
        for name, x in (("a", a), ("b", b)):
            if x.ndim != 3 or x.shape[1:] != expected or len(x) == 0:
                raise InputError(name, f"expected a motion of shape (T, {expected[0]}, 3), got {x.shape}")
        if len(a) != len(b):
            raise InputError("b", f"expected as many frames as a ({len(a)}), got {len(b)}")
        return a, b
