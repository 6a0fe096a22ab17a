"""``vfriend train | generate | eval generation``: model bundles, the friend, and how good it is.

Synthesised data on the command line: ``synth:ACTION`` (handshake, push or pull) or
``synth:all`` (all three) gives :data:`SYNTH_TAKES` takes an action, synthesised with seed
``--seed``. ``vfriend eval generation`` tests synthesised training data on takes of *other*
seeds: ``--test synth:...`` (or no ``--test`` at all, meaning the same actions) is synthesised
with seed ``--seed + TEST_SEED_OFFSET``, and ``--folds leave-one-pair-out`` leaves one take
out at a time.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from pipeline import skeleton
from pipeline.errors import InputError
from pipeline.evaluation.generation import cross_validate, evaluate_generation
from pipeline.mocap.bvh import write_bvh
from pipeline.mocap.native import save_interactions
from pipeline.mocap.sources import SYNTH_PREFIX, SYNTH_TAKES, TEST_SEED_OFFSET, load_clips, load_interactions_from
from pipeline.mocap.synth import ACTIONS, synthesize
from pipeline.models.bundle import ModelBundle, train_model
from pipeline.motion import Interaction, Motion


def _synth_actions(spec: str) -> list[str]:
    action = spec[len(SYNTH_PREFIX):]
    if action == "all":
        return list(ACTIONS)
    if action not in ACTIONS:
        raise InputError(spec, f"unknown synthesised action {action!r}; expected synth:all or one of "
                               + ", ".join(f"synth:{a}" for a in ACTIONS))
    return [action]


def load_data(paths: list[str], action: str | None = None, pairs: list[int] | None = None,
              seed: int = 0) -> list[Interaction]:
    """Two-person takes from the command line's data sources; ``synth:`` specs use ``seed``."""
    synth = [p for p in paths if str(p).startswith(SYNTH_PREFIX)]
    files = [p for p in paths if not str(p).startswith(SYNTH_PREFIX)]
    takes = load_interactions_from(files, pairs=pairs) if files else []
    if synth and pairs is not None:
        raise InputError("--pairs", "synthesised data has no pairs of people; select takes by seed instead")
    if synth and seed < 0:
        raise InputError("--seed", f"synthesised data needs a seed of at least 0, got {seed}")
    for spec in synth:
        for name in _synth_actions(spec):
            takes += synthesize(name, takes=SYNTH_TAKES, seed=seed)
    if action is not None:
        present = sorted({t.label for t in takes})
        takes = [t for t in takes if t.label == action]
        if not takes:
            raise InputError(" ".join(paths), f"no action {action!r}; present: {', '.join(present) or 'none'}")
    if not takes:
        raise InputError(" ".join(paths), "no two-person takes found")
    return takes


def train(args) -> int:
    """Train one action's model bundle and print a JSON summary line."""
    started = time.perf_counter()
    takes = load_data(args.data, action=args.action, pairs=args.pairs, seed=args.seed)
    labels = sorted({t.label for t in takes})
    if len(labels) > 1:
        raise InputError(" ".join(args.data), f"holds several actions ({', '.join(labels)}); choose one with --action")
    source = " ".join(args.data) + (f" pairs {','.join(map(str, args.pairs))}" if args.pairs else "")
    bundle = train_model(takes, n_states=args.states, seed=args.seed, source=source)
    bundle.save(args.out)
    print(json.dumps({
        "action": bundle.action,
        "frames": int(bundle.lengths.sum()),
        "takes": len(bundle.lengths),
        "joints": len(bundle.joints),
        "components": {"a": int(bundle.pca_a.n_components_), "b": int(bundle.pca_b.n_components_)},
        "states": bundle.n_states,
        "seconds": round(time.perf_counter() - started, 2),
        "out": str(args.out),
    }))
    return 0


def generate(args) -> int:
    """Generate the friend for each person-A motion of ``--input``; write A and B as one native file."""
    bundle = ModelBundle.load(args.model)
    if args.lag is not None and args.method != "viterbi":
        raise InputError("--lag", "online fixed-lag generation uses --method viterbi")
    as_bvh = Path(args.out).suffix.lower() == ".bvh"
    if args.bvh_person and not as_bvh:
        raise InputError("--bvh-person", "writes BVH files: give a .bvh --out")
    if as_bvh and bundle.joints != skeleton.JOINTS:
        raise InputError("--out", f"BVH is written for the canonical {skeleton.N_JOINTS}-vertex body; this model's "
                                  f"joints are {list(bundle.joints)}: write .npz")
    clips = load_clips(args.input, fps=bundle.fps, action=args.action, pairs=args.pairs)
    if args.action is None:
        clips = _takes_of_the_models_action(clips, bundle.action, " ".join(args.input))
    out = []
    for clip in clips:
        a = clip.a if isinstance(clip, Interaction) else clip
        if a.joints != bundle.joints:
            raise InputError(a.name or " ".join(args.input),
                             f"joint set {list(a.joints)} differs from the model's {list(bundle.joints)}")
        b = bundle.generate(a.positions, method=args.method, lag=args.lag)
        name = clip.name or Path(args.input[0]).stem
        meta = {"generated": True, "model": str(args.model), "method": args.method, "lag": args.lag,
                "input": " ".join(args.input)}
        out.append(Interaction(a, Motion(b, bundle.joints, bundle.fps, f"{name}/friend"), bundle.action,
                               name=name, meta=meta))
    if as_bvh:
        written = _write_bvh(Path(args.out), out, args.bvh_person)
    else:
        save_interactions(args.out, out)
        written = [str(args.out)]
    print(json.dumps({"action": bundle.action, "takes": len(out), "frames": sum(t.frames for t in out),
                      "method": args.method, "lag": args.lag, "out": str(args.out), "files": written}))
    return 0


def _write_bvh(path: Path, takes: list[Interaction], person: bool) -> list[str]:
    """The friend of each take as BVH (``path``, or ``STEM_K.bvh`` for take K of several), and with
    ``person`` A beside it (``STEM.person.bvh``); the takes are on the canonical body."""
    written = []
    for k, take in enumerate(takes):
        stem = path.with_suffix("") if len(takes) == 1 else path.with_name(f"{path.stem}_{k}")
        written.append(str(write_bvh(stem.with_suffix(".bvh"), take.b.positions, take.fps)))
        if person:
            written.append(str(write_bvh(stem.with_name(stem.name + ".person.bvh"), take.a.positions, take.fps)))
    return written


def _takes_of_the_models_action(clips: list, action: str, source: str) -> list:
    """Where the input holds takes of several actions, those of the model's ``action``: a
    model generates the partner of its own action (``--action`` asks for another on purpose)."""
    labels = sorted({c.label for c in clips if isinstance(c, Interaction)})
    if len(labels) <= 1:
        return clips
    if action not in labels:
        raise InputError(source, f"holds takes of {', '.join(labels)} but none of the model's action {action!r}: "
                                 "choose the takes with --action")
    return [c for c in clips if not isinstance(c, Interaction) or c.label == action]


def _same_files(paths: list[str], others: list[str]) -> bool:
    """Whether two lists of data paths name the same files or folders."""
    return {Path(p).resolve() for p in paths} == {Path(p).resolve() for p in others}


def eval_generation(args) -> int:
    """Train on ``--data`` and test on ``--test`` (or cross-validate); print one JSON report."""
    if args.folds is not None:
        if args.test is not None or args.test_pairs is not None:
            raise InputError("--folds", "cross-validation tests on the training data itself; drop --test/--test-pairs")
        data = load_data(args.data, pairs=args.train_pairs, seed=args.seed)
        result = cross_validate(data, folds=args.folds, seed=args.seed, n_states=args.states)
    else:
        test_paths = args.test if args.test is not None else args.data
        synthesised = any(str(p).startswith(SYNTH_PREFIX) for p in test_paths)
        if not synthesised and args.test is None and args.test_pairs is None:
            raise InputError("--test", "give test data (--test PATH or --test-pairs), or --folds leave-one-pair-out")
        # Testing on the training files (synthesised tests are drawn with other seeds) needs
        # held-out pairs, whether the test data was left out or named again.
        if not synthesised and _same_files(test_paths, args.data):
            if args.test_pairs is None:
                raise InputError("--test", "is the training data itself; test on other files, on held-out pairs "
                                           "(--train-pairs and --test-pairs), or use --folds leave-one-pair-out")
            if args.train_pairs is None:
                raise InputError("--train-pairs", "with the test pairs taken from the training data, say which pairs train")
            overlap = sorted(set(args.train_pairs) & set(args.test_pairs))
            if overlap:
                raise InputError("--test-pairs", f"pairs {overlap} are also training pairs; test on held-out pairs")
        train_takes = load_data(args.data, pairs=args.train_pairs, seed=args.seed)
        test_takes = load_data(test_paths, pairs=args.test_pairs, seed=args.seed + TEST_SEED_OFFSET)
        result = evaluate_generation(train_takes, test_takes, seed=args.seed, n_states=args.states)
        result["parameters"].update(data=args.data, test=test_paths, train_pairs=args.train_pairs,
                                    test_pairs=args.test_pairs)
    print(json.dumps(result))
    return 0
