"""The ``vfriend`` command.

The parser is declared here, in one place, so ``vfriend --help`` shows the whole contract; each
command's work lives in ``service/commands/<group>.py`` as ``def <name>(args) -> int`` and is
imported only when that command runs, so ``vfriend --help`` stays fast.

Bad input (:class:`pipeline.errors.InputError`) is reported as one line ``error: FILE: problem``
with exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# The pipeline runs several numpy stages at once on worker threads; multi-threaded BLAS on top
# of that oversubscribes the cores and is several times slower for its small matrices.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

from pipeline.errors import InputError


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 320x240, got {text!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"image size must be between 16 and 4096 pixels a side, got {text!r}")
    return w, h


def _int_list(text: str, what: str, example: str) -> list[int]:
    """``"1,2,3"`` → ``[1, 2, 3]`` (empty items skipped); ``what`` and ``example`` word the error."""
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of {what} such as {example}, got {text!r}") from None


def _pairs(text: str) -> list[int]:
    return _int_list(text, "pair numbers", "1,2,3")


def _frame_list(text: str) -> list[int]:
    frames = _int_list(text, "frame numbers", "0,100,200")
    if not frames:
        raise argparse.ArgumentTypeError("expected at least one frame number")
    return frames


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer ≥ 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer ≥ 0, got {value}")
    return value


DATA_HELP = ("a BVH file (and its partner's BVH for a pair), a folder in the two-person text format "
             "(hhi-butepage), a native .npz interaction file, or synth:ACTION")


def _command(sub, name: str, target: str, help: str) -> argparse.ArgumentParser:
    parser = sub.add_parser(name, help=help, description=help)
    parser.set_defaults(target=target)
    return parser


def _video_source_arguments(p: argparse.ArgumentParser, verb: str) -> None:
    """Where the background is learnt from, and how much of the video to ``verb``."""
    p.add_argument("--background-frames", type=_positive_int, default=None,
                   help="learn the background from the first N frames (default: found automatically in frames sampled across the video)")
    p.add_argument("--background-clip", default=None, help="learn the background from a separate video of the empty scene")
    p.add_argument("--max-frames", type=_positive_int, default=None, help=f"{verb} only the first N frames")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vfriend", description="Virtual Friend: a virtual partner who reacts to a real person in video.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    # --- data -------------------------------------------------------------------------------
    data = sub.add_parser("data", help="motion data: synthesise, inspect, draw").add_subparsers(dest="data_command", required=True, metavar="COMMAND")
    p = _command(data, "synth", "service.commands.data:synth", "synthesise two-person interaction takes")
    p.add_argument("--action", required=True, help="handshake, push or pull")
    p.add_argument("--takes", type=_positive_int, default=4, help="number of takes (default 4)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--frames", type=_positive_int, default=None, help="frames per take (default about 150)")
    p.add_argument("--out", required=True, help="output .npz interaction file")
    p = _command(data, "inspect", "service.commands.data:inspect", "describe motion files as JSON")
    p.add_argument("path", nargs="+", metavar="PATH", help=DATA_HELP)
    p.add_argument("--json", action="store_true", help="print one JSON object (the default and only format)")
    p = _command(data, "sheet", "service.commands.data:sheet", "draw a contact sheet of a motion at 8 instants")
    p.add_argument("path", nargs="+", metavar="PATH", help=DATA_HELP)
    p.add_argument("--out", required=True, help="output PNG file")

    # --- models -----------------------------------------------------------------------------
    p = _command(sub, "train", "service.commands.models:train", "train one model bundle for one action")
    p.add_argument("--data", nargs="+", required=True, metavar="PATH", help=DATA_HELP)
    p.add_argument("--action", default=None, help="which action to train on where the data holds several")
    p.add_argument("--pairs", type=_pairs, default=None, help="which pairs of a two-person text folder to use, e.g. 1,2,3")
    p.add_argument("--states", type=_positive_int, default=None, help="HMM states (default: chosen by BIC in 20-40)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output model bundle .npz")
    p = _command(sub, "generate", "service.commands.models:generate", "generate the friend for a person-A motion")
    p.add_argument("--model", required=True, help="model bundle .npz")
    p.add_argument("--input", nargs="+", required=True, metavar="PATH", help="person A's motion: " + DATA_HELP)
    p.add_argument("--action", default=None,
                   help="which action's takes to use where the input holds several (default: the model's action)")
    p.add_argument("--pairs", type=_pairs, default=None, help="which pairs of a two-person text folder to use, e.g. 4")
    p.add_argument("--method", choices=("viterbi", "paper"), default="viterbi")
    p.add_argument("--lag", type=_non_negative_int, default=None, help="online fixed-lag generation with this lag in frames")
    p.add_argument("--out", required=True, help="output .npz interaction file (A as given, B generated), or a .bvh "
                                                "file of the friend (one a take: NAME.bvh, or NAME_TAKE.bvh for several)")
    p.add_argument("--bvh-person", action="store_true",
                   help="with a .bvh --out, also write person A beside each friend as NAME.person.bvh")

    # --- vision -----------------------------------------------------------------------------
    p = _command(sub, "render-actor", "service.commands.render:render_actor", "render a person moving by a motion into a video with ground truth")
    p.add_argument("--motion", nargs="+", required=True, metavar="PATH", help=DATA_HELP)
    p.add_argument("--person", choices=("A", "B"), default="A")
    p.add_argument("--take", type=_non_negative_int, default=0, help="which take of a multi-take file (default 0)")
    p.add_argument("--background", default=None, help="background image (default: a procedural room)")
    p.add_argument("--size", type=_size, default=(320, 240), help="WIDTHxHEIGHT (default 320x240)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output folder")
    p = _command(sub, "track", "service.commands.tracking:track", "track the person in a video with the annealed particle filter")
    p.add_argument("video")
    p.add_argument("--model", required=True)
    p.add_argument("--camera", default=None, help="camera.json (default: the documented default camera)")
    p.add_argument("--layers", type=_positive_int, default=10)
    p.add_argument("--particles", type=_positive_int, default=256)
    _video_source_arguments(p, "track")
    p.add_argument("--calibrate", action="store_true", help="estimate the camera from the people in the video first (see vfriend calibrate)")
    p.add_argument("--stature", type=float, default=1.7, help="with --calibrate: the people's assumed height, metres (default 1.7)")
    p.add_argument("--estimate-size", action="store_true", help="estimate the person's size from the silhouettes instead of using the model's")
    p.add_argument("--smooth", type=_non_negative_int, default=0, metavar="N",
                   help="afterwards, smooth the root and heading over N frames either side (offline; default 0: the tracker's own output)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output POSES.npz")
    p.add_argument("--sheet", default=None, metavar="PNG",
                   help="also draw the tracked poses over frames of the video into this contact sheet")
    p.add_argument("--sheet-frames", type=_frame_list, default=None, metavar="LIST",
                   help="with --sheet: which frames, e.g. 0,100,200 (default: 8 spread over the video)")
    p = _command(sub, "calibrate", "service.commands.tracking:calibrate",
                 "estimate the camera (height, pitch, field of view) from people walking and standing in a video")
    p.add_argument("video")
    p.add_argument("--stature", type=float, default=1.7, help="the people's assumed height, metres (default 1.7)")
    _video_source_arguments(p, "look at")
    p.add_argument("--out", required=True, help="output camera.json")

    # --- evaluation -------------------------------------------------------------------------
    ev = sub.add_parser("eval", help="measure quality").add_subparsers(dest="eval_command", required=True, metavar="COMMAND")
    p = _command(ev, "generation", "service.commands.models:eval_generation", "evaluate friend generation against real partners")
    p.add_argument("--data", nargs="+", required=True, metavar="PATH", help="training data: " + DATA_HELP)
    p.add_argument("--test", nargs="+", default=None, metavar="PATH", help="test data (default: the training data with --test-pairs)")
    p.add_argument("--train-pairs", type=_pairs, default=None)
    p.add_argument("--test-pairs", type=_pairs, default=None)
    p.add_argument("--folds", choices=("leave-one-pair-out",), default=None)
    p.add_argument("--states", type=_positive_int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object (the default and only format)")
    p = _command(ev, "tracking", "service.commands.tracking:eval_tracking", "render a motion, track it, report 3D error")
    p.add_argument("--model", required=True)
    p.add_argument("--motion", nargs="+", required=True, metavar="PATH", help=DATA_HELP)
    p.add_argument("--person", choices=("A", "B"), default=None, help="which person of a pair to render (default: B for a BVH pair, else A)")
    p.add_argument("--take", type=_non_negative_int, default=0, help="which take of a multi-take file (default 0)")
    p.add_argument("--size", type=_size, default=(320, 240))
    p.add_argument("--layers", type=_positive_int, default=10)
    p.add_argument("--particles", type=_positive_int, default=256)
    p.add_argument("--seed", type=int, default=0,
                   help="seeds the rendering and the tracker; synth:ACTION takes use seed + 1000 (not the training takes)")
    p.add_argument("--estimate-size", action="store_true", help="the tracker estimates the person's size (default: the model's)")
    p.add_argument("--smooth", type=_non_negative_int, default=0, metavar="N",
                   help="measure the track with its root and heading smoothed over N frames either side (default 0: online output)")
    p.add_argument("--smooth-lead", type=_non_negative_int, default=None, metavar="L",
                   help="with --smooth: use only L frames ahead (what a stream could give L frames late; default N)")
    p.add_argument("--json", action="store_true", help="print one JSON object (the default and only format)")
    p = _command(ev, "real", "service.commands.tracking:eval_real",
                 "track labelled real clips (BII Sneeze-Cough names): facing, raised hands followed, frames tracked")
    p.add_argument("folder", help="a folder of clips named SUBJECT_G_ACTION_STD|WLK_FCE|LFT|RGT.avi")
    p.add_argument("--model", default=None, help="the model bundle (default: trained on synth:handshake, as `vfriend train` does)")
    p.add_argument("--subjects", type=lambda text: [s.strip() for s in text.split(",") if s.strip()], default=None,
                   metavar="S001,S002", help="only these subjects (default: all in the folder)")
    p.add_argument("--layers", type=_positive_int, default=10)
    p.add_argument("--particles", type=_positive_int, default=256)
    p.add_argument("--seed", type=int, default=0, help="seeds the tracker")
    p.add_argument("--work-dir", default=None, help="keep each subject's median background here")
    p.add_argument("--json", action="store_true", help="print one JSON object (the default and only format)")
    p = _command(ev, "background", "service.commands.background:eval_background", "F1 and speed of the background subtraction methods")
    p.add_argument("--json", action="store_true")

    # --- the product ------------------------------------------------------------------------
    p = _command(sub, "run", "service.commands.run:run", "run the streaming pipeline on a video")
    p.add_argument("video")
    p.add_argument("--model", required=True)
    p.add_argument("--camera", default=None)
    p.add_argument("--lag", type=_non_negative_int, default=10)
    p.add_argument("--layers", type=_positive_int, default=10)
    p.add_argument("--particles", type=_positive_int, default=256)
    _video_source_arguments(p, "process")
    p.add_argument("--overlay-skeleton", action="store_true", help="draw the tracked person's skeleton too")
    p.add_argument("--smooth", type=_non_negative_int, default=12, metavar="N",
                   help="stream the person with root and heading smoothed over N frames before and min(N, lag) after (default 12; 0: off)")
    p.add_argument("--estimate-size", action="store_true", help="the tracker estimates the person's size (default: the model's)")
    p.add_argument("--seed", type=int, default=0, help="the tracker's random seed (default 0)")
    p.add_argument("--out", required=True)
    p = _command(sub, "demo", "service.commands.run:demo", "the main job on the built-in synthesiser")
    p.add_argument("--action", choices=("handshake", "push", "pull"), default="handshake")
    p.add_argument("--seed", type=int, default=0, help="the tracker's random seed (default 0; the video and the model stay the same)")
    p.add_argument("--out", default="demo-output")
    p = _command(sub, "serve", "service.commands.serve:serve", "start the HTTP/WebSocket service")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--data-dir", default=None, help="where the database, models and job files live (default: $VFRIEND_DATA_DIR or ./vfriend-data)")
    p.add_argument("--concurrency", type=_positive_int, default=None, help="jobs run at once (default: $VFRIEND_CONCURRENCY or 1)")
    p.add_argument("--samples", action="append", default=[], metavar="DIR", help="a folder of sample videos the web page offers (repeatable)")
    p.add_argument("--redis", default=None, metavar="URL",
                   help="run distributed: job state, queue and pose streams in this Redis, shared with other "
                        "replicas and workers (default: $VFRIEND_REDIS_URL, else SQLite and in-process workers)")
    p.add_argument("--workers", type=_non_negative_int, default=None,
                   help="with --redis: jobs this process runs at once (0: serve the API only; default: --concurrency)")
    p = _command(sub, "worker", "service.commands.serve:worker", "run jobs from a Redis queue (no HTTP)")
    p.add_argument("--redis", default=None, metavar="URL", help="the Redis the API replicas use (default: $VFRIEND_REDIS_URL)")
    p.add_argument("--data-dir", default=None, help="the data dir the API replicas share (default: $VFRIEND_DATA_DIR or ./vfriend-data)")
    p.add_argument("--name", default=None, help="this worker's consumer name (default: host-pid); a worker restarted "
                                                "under the same name first finishes the jobs it had taken")
    p.add_argument("--concurrency", type=_positive_int, default=None, help="jobs run at once (default: $VFRIEND_CONCURRENCY or 1)")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    module_name, function_name = args.target.split(":")
    command = getattr(importlib.import_module(module_name), function_name)
    try:
        return int(command(args) or 0)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
