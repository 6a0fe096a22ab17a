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

from ..errors import InputError
from ..models.bundle import ModelBundle, TrainingParameters, train_model
from ..motion import Interaction
from .classifier import ActionClassifier
from .metrics import contact_frame, hand_distance, jerk, mpjpe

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


def score_take(take: Interaction, generated: dict[str, np.ndarray], classifier: ActionClassifier | None) -> dict:
    """Per-take figures (metres, m/s³, booleans) for each method's generated B ``(T, J, 3)``."""
    a, b, joints = take.a.positions, take.b.positions, take.joints
    contact = take.label in CONTACT_ACTIONS
    real_contact = _contact_distance(a, b, joints) if contact else None
    real_jerk = jerk(b, take.fps)
    record = {
        "label": take.label, "name": take.name, "group": group_of(take), "frames": take.frames,
        "real": {"jerk": real_jerk,
                 "recognised": None if classifier is None else classifier.predict(a, b) == take.label},
        "methods": {},
    }
    for method, b_gen in generated.items():
        record["methods"][method] = {
            "mpjpe": mpjpe(b_gen, b),
            "contact": _contact_distance(a, b_gen, joints) - real_contact if contact else None,
            "jerk": jerk(b_gen, take.fps),
            "recognised": None if classifier is None else classifier.predict(a, b_gen) == take.label,
        }
    return record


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
        "real": {"recognised": _fraction(r["real"]["recognised"] for r in records)},
        "methods": {},
    }
    for method in records[0]["methods"]:
        rows = [r["methods"][method] for r in records]
        contact = [row["contact"] for row in rows if row["contact"] is not None]
        report["methods"][method] = {
            "mpjpe_mm": float(np.average([row["mpjpe"] for row in rows], weights=frames) * 1000),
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
                     parameters: TrainingParameters | None = None) -> list[dict]:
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
    return [score_take(take, _generate(models[take.label], take.a.positions, lag), classifier) for take in test]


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
    for group in groups:
        train = [it for it in data if group_of(it) != group]
        test = [it for it in data if group_of(it) == group]
        records = evaluate_records(train, test, seed=seed, n_states=n_states, lag=lag, parameters=parameters)
        pooled += records
        fold_reports.append({"held_out": group, "takes": len(records), "overall": summarise(records)})
    result = report(pooled)
    result["folds"] = fold_reports
    result["parameters"] = _parameters(data, seed, n_states, lag, parameters) | {"folds": folds}
    return result


def _parameters(train, seed, n_states, lag, parameters) -> dict:
    return {"seed": seed, "n_states": n_states if n_states is not None else "bic", "lag": lag,
            "train_takes": len(train), "training": asdict(parameters or TrainingParameters())}
