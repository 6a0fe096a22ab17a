"""Evaluation of friend generation on held-out takes: what replaces the paper's ten observers.

For every test take the friend is generated from the take's *real* A with the model of its
action, and compared with the take's real B:

- ``mpjpe_mm`` — mean per-joint position error of the generated B against the real B, mm,
  averaged over all frames (takes weighted by their length);
- ``contact_error_mm`` — for contact actions (:data:`CONTACT_ACTIONS`), the hand-to-hand
  distance at the moment of contact, generated minus real, mm, averaged over takes. The moment
  of contact of each pair is where its hands come closest (:func:`pipeline.evaluation.metrics.contact_frame`),
  so the figure says whether the friend's hand reaches A's as the real partner's did: positive
  is a hand that stops short ("floating"), negative one that goes through. ``contact_abs_error_mm``
  is the mean of its absolute value. ``None`` where no take is of a contact action;
- ``jerk_ratio`` — mean jerk of the generated B over mean jerk of the real B (1 is as smooth
  as real, above 1 is "wobbly");
- ``root_relative_mpjpe_mm`` and ``placement_error_mm`` — MPJPE split into *how it moves*
  (each pose's floor root moved to the origin first) and *where it stands* (the floor distance
  between the generated and the real root), mm;
- ``fd`` — realism: the Fréchet distance between the generated and the real partners' feature
  distributions (:class:`PartnerFeatures`: B in A's body frame, joint positions and velocities,
  in a PCA space fitted on the *training* partners), pooled per action (and per fold when
  cross-validating), frame-weighted over actions. ``real.fd_real_vs_real`` is the same between
  two disjoint halves of the real test partners (alternate takes; the two halves in time of
  a single take) — the figure a perfect generator would score, sample noise included;
- ``contact_hit`` — of the real contact frames (each take's real pair within the contact
  thresholds of the model's learnt contact pairs, :mod:`pipeline.models.contact`), the fraction
  where the generated contact joint is within 4 cm of A's contact point (``real.contact_hit``:
  the real partner's own rate); ``contact_onset_error_s`` — seconds between the first real and
  the first generated contact frame, mean over takes with real contact (a friend that never
  touches counts as touching at the end of the take); ``None`` for actions without contact;
- ``penetration_frames`` — the fraction of frames where a cone of the friend and one of A
  overlap by more than 1 cm, pairs of cones at contact joints excepted (``real.penetration_frames``
  for the real partner);
- ``recognised`` — the fraction of takes whose ``(A, generated B)`` an
  :class:`~pipeline.evaluation.classifier.ActionClassifier` trained on the real training pairs
  labels with the take's action; ``real.recognised`` is the same for ``(A, real B)``. ``None``
  when the training data holds a single action (nothing to tell it from).

Methods (all from the same trained models, in the same run):

- ``trellis_viterbi``, ``trellis_paper`` — offline trellis generation (the two searches);
- ``online_viterbi`` — fixed-lag online trellis (``lag`` frames, default 10);
- ``nearest_neighbour`` — per frame, the B frame paired with the nearest A frame;
- ``state_mean`` — the dual HMM's Viterbi state means of B;
- ``mean_pose`` — B's mean training pose, motionless in A's reference frame: the figure a pose
  error gives a partner who does nothing but stand where partners stand.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict

import numpy as np

from .. import body_frame, cones
from ..errors import InputError
from ..models.bundle import ModelBundle, TrainingParameters, train_model
from ..models.contact import checked_cone_pairs, contact_flags, site_distances
from ..models.pca import PCA
from ..motion import Interaction
from .classifier import ActionClassifier
from .metrics import (
    contact_frame,
    contact_hits,
    contact_onset_error,
    frechet_distance,
    hand_distance,
    jerk,
    mpjpe,
    penetration_fraction,
    placement_error,
    root_relative_mpjpe,
)

#: Actions whose partners touch: hand-to-hand contact is measured for these.
CONTACT_ACTIONS = ("handshake", "push", "pull", "shaking", "rocket", "parachute")
METHODS = ("trellis_viterbi", "trellis_paper", "online_viterbi", "nearest_neighbour", "state_mean", "mean_pose")
FOLDS = ("leave-one-pair-out",)


def group_of(interaction: Interaction):
    """The fold a take belongs to: its ``meta["pair"]`` (a real pair of people), else, for
    synthesised takes (each a different cast), ``"seed S take K"`` from ``meta``, else its name."""
    meta = interaction.meta
    if "pair" in meta:
        return meta["pair"]
    if "seed" in meta and "take" in meta:
        return f"seed {meta['seed']} take {meta['take']}"
    return interaction.name


class PartnerFeatures:
    """The feature space ``fd`` is measured in: per frame, B in A's body frame (joint positions,
    metres, and velocities, m/s), each block divided by its RMS over the training partners so
    both weigh alike, then PCA-reduced (95 % of the energy) — all fitted on the training pairs.

    ``fit(takes)``; ``transform(a, b, fps)``: ``(T, J, 3)`` twice → ``(T, K)``.
    """

    def fit(self, takes: list[Interaction]) -> "PartnerFeatures":
        raw = [self._raw(t.a.positions, t.b.positions, t.joints, t.fps) for t in takes]
        position, velocity = (np.concatenate([r[k] for r in raw]) for k in (0, 1))
        self.scale_ = (float(np.sqrt(np.mean(position**2))), max(float(np.sqrt(np.mean(velocity**2))), 1e-9))
        self.pca_ = PCA(energy=0.95).fit(np.hstack([position / self.scale_[0], velocity / self.scale_[1]]))
        return self

    @staticmethod
    def _raw(a, b, joints, fps):
        local = body_frame.relative_to(b, a, joints).reshape(len(a), -1)
        velocity = np.zeros_like(local)
        velocity[1:] = (local[1:] - local[:-1]) * fps
        velocity[0] = velocity[1] if len(local) > 1 else 0.0
        return local, velocity

    def transform(self, a, b, joints, fps) -> np.ndarray:
        position, velocity = self._raw(a, b, joints, fps)
        return self.pca_.transform(np.hstack([position / self.scale_[0], velocity / self.scale_[1]]))


def _generate(bundle: ModelBundle, a: np.ndarray, lag: int) -> dict[str, np.ndarray]:
    return {
        "trellis_viterbi": bundle.generate(a, method="viterbi"),
        "trellis_paper": bundle.generate(a, method="paper"),
        "online_viterbi": bundle.generate(a, method="viterbi", lag=lag),
        "nearest_neighbour": bundle.nearest_neighbour(a),
        "state_mean": bundle.state_mean(a),
        "mean_pose": bundle.mean_pose(a),
    }


def _contact_distance(a: np.ndarray, b: np.ndarray, joints) -> float:
    return float(hand_distance(a, b, joints)[contact_frame(a, b, joints)])


def _touching(a, b, take: Interaction, bundle: ModelBundle | None, real_contact) -> dict:
    """Contact and penetration figures of one B against the take's A."""
    joints = take.joints
    stature_b = cones.stature_of(b, joints)
    pairs = bundle.contact.pairs_ if bundle is not None and bundle.contact is not None else np.zeros((0, 2), np.intp)
    out = {"penetration": penetration_fraction(a, b, joints, checked_cone_pairs(pairs, joints),
                                               cones.stature_of(a, joints), stature_b),
           "contact_hits": None, "contact_frames": None, "onset_error": None}
    if len(pairs) and real_contact.any():
        distance = site_distances(a, b, pairs, joints, stature_b)
        out["contact_hits"], out["contact_frames"] = contact_hits(real_contact, distance)
        out["onset_error"] = contact_onset_error(real_contact, contact_flags(a, b, pairs, joints, stature_b), take.fps)
    return out


def score_take(take: Interaction, generated: dict[str, np.ndarray], classifier: ActionClassifier | None,
               bundle: ModelBundle | None = None, features: PartnerFeatures | None = None, space: int = 0) -> dict:
    """Per-take figures (metres, m/s³, booleans) for each method's generated B ``(T, J, 3)``.

    ``bundle`` (the take's model) gives the contact pairs; ``features`` the space ``fd`` is
    measured in (its samples are kept under ``"features"``; ``space`` tells apart records whose
    features come from differently fitted spaces, e.g. folds)."""
    a, b, joints = take.a.positions, take.b.positions, take.joints
    contact = take.label in CONTACT_ACTIONS
    real_contact_distance = _contact_distance(a, b, joints) if contact else None
    real_jerk = jerk(b, take.fps)
    pairs = bundle.contact.pairs_ if bundle is not None and bundle.contact is not None else np.zeros((0, 2), np.intp)
    real_contact = contact_flags(a, b, pairs, joints, cones.stature_of(b, joints))
    record = {
        "label": take.label, "name": take.name, "group": group_of(take), "frames": take.frames,
        "fps": take.fps, "space": space,
        "real": {"jerk": real_jerk,
                 "recognised": None if classifier is None else classifier.predict(a, b) == take.label,
                 "features": None if features is None else features.transform(a, b, joints, take.fps),
                 **_touching(a, b, take, bundle, real_contact)},
        "methods": {},
    }
    for method, b_gen in generated.items():
        record["methods"][method] = {
            "mpjpe": mpjpe(b_gen, b),
            "root_relative_mpjpe": root_relative_mpjpe(b_gen, b, joints),
            "placement_error": placement_error(b_gen, b, joints),
            "contact": _contact_distance(a, b_gen, joints) - real_contact_distance if contact else None,
            "jerk": jerk(b_gen, take.fps),
            "recognised": None if classifier is None else classifier.predict(a, b_gen) == take.label,
            "features": None if features is None else features.transform(a, b_gen, joints, take.fps),
            **_touching(a, b_gen, take, bundle, real_contact),
        }
    return record


def _pooled_fd(records: list[dict], method: str | None) -> float | None:
    """Frame-weighted mean over (space, action) groups of the Fréchet distance between the
    method's features (``None``: one half of the real partners) and the real partners' (the
    other half when ``method`` is None)."""
    groups = defaultdict(list)
    for r in records:
        if r["real"]["features"] is not None:
            groups[(r["space"], r["label"])].append(r)
    values, weights = [], []
    for rs in groups.values():
        if method is None:
            if len(rs) >= 2:
                first = np.concatenate([r["real"]["features"] for r in rs[0::2]])
                second = np.concatenate([r["real"]["features"] for r in rs[1::2]])
            else:
                half = len(rs[0]["real"]["features"]) // 2
                first, second = rs[0]["real"]["features"][:half], rs[0]["real"]["features"][half:]
            generated = first
            real = second
        else:
            generated = np.concatenate([r["methods"][method]["features"] for r in rs])
            real = np.concatenate([r["real"]["features"] for r in rs])
        if len(generated) < 2 or len(real) < 2:
            continue
        values.append(frechet_distance(generated, real))
        weights.append(sum(r["frames"] for r in rs))
    return float(np.average(values, weights=weights)) if values else None


def _contact_summary(rows: list[dict]) -> dict:
    hits = [row["contact_hits"] for row in rows if row["contact_hits"] is not None]
    frames = [row["contact_frames"] for row in rows if row["contact_frames"] is not None]
    onset = [row["onset_error"] for row in rows if row["onset_error"] is not None]
    weights = [row["frames"] for row in rows]
    return {
        "contact_hit": float(np.sum(hits) / np.sum(frames)) if frames and np.sum(frames) else None,
        "contact_onset_error_s": float(np.mean(onset)) if onset else None,
        "penetration_frames": float(np.average([row["penetration"] for row in rows], weights=weights)),
    }


def _fraction(flags) -> float | None:
    flags = [f for f in flags if f is not None]
    return float(np.mean(flags)) if flags else None


def summarise(records: list[dict]) -> dict:
    """One REPORT from per-take records (see the module docstring for the figures)."""
    frames = np.array([r["frames"] for r in records], float)
    real_jerk = np.mean([r["real"]["jerk"] for r in records])
    report = {
        "takes": len(records),
        "frames": int(frames.sum()),
        "real": {"recognised": _fraction(r["real"]["recognised"] for r in records),
                 "fd_real_vs_real": _pooled_fd(records, None),
                 **_contact_summary([r["real"] | {"frames": r["frames"]} for r in records])},
        "methods": {},
    }
    for method in records[0]["methods"]:
        rows = [r["methods"][method] for r in records]
        contact = [row["contact"] for row in rows if row["contact"] is not None]
        report["methods"][method] = {
            "mpjpe_mm": float(np.average([row["mpjpe"] for row in rows], weights=frames) * 1000),
            "root_relative_mpjpe_mm": float(np.average([row["root_relative_mpjpe"] for row in rows], weights=frames) * 1000),
            "placement_error_mm": float(np.average([row["placement_error"] for row in rows], weights=frames) * 1000),
            "fd": _pooled_fd(records, method),
            **_contact_summary([row | {"frames": r["frames"]} for row, r in zip(rows, records)]),
            "contact_error_mm": float(np.mean(contact) * 1000) if contact else None,
            "contact_abs_error_mm": float(np.mean(np.abs(contact)) * 1000) if contact else None,
            "jerk_ratio": float(np.mean([row["jerk"] for row in rows]) / real_jerk) if real_jerk > 0 else None,
            "recognised": _fraction(row["recognised"] for row in rows),
        }
    return report


def report(records: list[dict]) -> dict:
    """``{"actions": {label: REPORT}, "overall": REPORT}`` from per-take records."""
    by_action = defaultdict(list)
    for r in records:
        by_action[r["label"]].append(r)
    return {"actions": {label: summarise(rs) for label, rs in sorted(by_action.items())},
            "overall": summarise(records)}


def train_models(train: list[Interaction], n_states: int | None = None, seed: int = 0,
                 parameters: TrainingParameters | None = None) -> dict[str, ModelBundle]:
    """One :class:`ModelBundle` per action of ``train``."""
    by_action = defaultdict(list)
    for it in train:
        by_action[it.label].append(it)
    return {label: train_model(takes, n_states=n_states, seed=seed, parameters=parameters,
                               source=f"{len(takes)} takes")
            for label, takes in sorted(by_action.items())}


def train_classifier(train: list[Interaction], seed: int = 0) -> ActionClassifier | None:
    """The classifier of the real training pairs, or None when they hold a single action."""
    if len({it.label for it in train}) < 2:
        return None
    return ActionClassifier(random_state=seed).fit(train)


def evaluate_records(train: list[Interaction], test: list[Interaction], seed: int = 0,
                     n_states: int | None = None, lag: int = 10,
                     parameters: TrainingParameters | None = None, space: int = 0) -> list[dict]:
    """Train on ``train``, generate and score every take of ``test``: one record a test take."""
    if not train:
        raise InputError("train", "no training takes")
    if not test:
        raise InputError("test", "no test takes")
    models = train_models(train, n_states=n_states, seed=seed, parameters=parameters)
    missing = sorted({it.label for it in test} - set(models))
    if missing:
        raise InputError("test", f"no training takes of {missing} (the training data has {sorted(models)})")
    classifier = train_classifier(train, seed=seed)
    features = {label: PartnerFeatures().fit([it for it in train if it.label == label]) for label in models}
    return [score_take(take, _generate(models[take.label], take.a.positions, lag), classifier,
                       bundle=models[take.label], features=features[take.label], space=space) for take in test]


def evaluate_generation(train: list[Interaction], test: list[Interaction], seed: int = 0,
                        n_states: int | None = None, lag: int = 10,
                        parameters: TrainingParameters | None = None) -> dict:
    """Train one model per action of ``train`` and a classifier on its pairs; generate B for
    every take of ``test`` from its real A and report ``{"actions": {label: REPORT},
    "overall": REPORT}`` (see the module docstring), plus ``"parameters"``."""
    records = evaluate_records(train, test, seed=seed, n_states=n_states, lag=lag, parameters=parameters)
    result = report(records)
    result["parameters"] = _parameters(train, seed, n_states, lag, parameters)
    return result


def cross_validate(data: list[Interaction], folds: str = "leave-one-pair-out", seed: int = 0,
                   n_states: int | None = None, lag: int = 10,
                   parameters: TrainingParameters | None = None) -> dict:
    """Leave one group out (:func:`group_of`: the pair of people, or the seed/take of
    synthesised data): train on the rest, test on it, and pool all test takes into one report.

    Returns the report of :func:`evaluate_generation` over the pooled takes, plus
    ``"folds": [{"held_out": group, "takes": n, "overall": REPORT}, ...]``.
    """
    if folds not in FOLDS:
        raise InputError("folds", f"expected one of {FOLDS}, got {folds!r}")
    groups = sorted({group_of(it) for it in data}, key=str)
    if len(groups) < 2:
        raise InputError("data", f"cross-validation needs takes of at least two pairs (or seeds), got {groups}")
    pooled, fold_reports = [], []
    for space, group in enumerate(groups):
        train = [it for it in data if group_of(it) != group]
        test = [it for it in data if group_of(it) == group]
        records = evaluate_records(train, test, seed=seed, n_states=n_states, lag=lag, parameters=parameters,
                                   space=space)
        pooled += records
        fold_reports.append({"held_out": group, "takes": len(records), "overall": summarise(records)})
    result = report(pooled)
    result["folds"] = fold_reports
    result["parameters"] = _parameters(data, seed, n_states, lag, parameters) | {"folds": folds}
    return result


def _parameters(train, seed, n_states, lag, parameters) -> dict:
    return {"seed": seed, "n_states": n_states if n_states is not None else "bic", "lag": lag,
            "train_takes": len(train), "training": asdict(parameters or TrainingParameters())}
