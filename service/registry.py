"""Model registry: built-in synthesised models, models trained from uploads, their files and state.

A model is a :class:`pipeline.models.bundle.ModelBundle` file ``<data_dir>/models/<id>.npz``
and a row in the store (state ``training`` → ``ready`` | ``failed``). Trainings run one at a
time on a background thread, in the order asked for, so they never starve the event loop and
take at most one core from running jobs.

**Built-in models** (``synth-handshake``, ``synth-push``, ``synth-pull``; see
:attr:`Settings.builtin_models`) are trained from the procedural synthesiser on first start
and cached: next to each file, ``<id>.json`` records the recipe it was built with (action,
takes, seed, HMM states, bundle format version). At start a built-in whose file and recipe
match is used as it is; otherwise it is (re)built in the background. ``/readyz`` answers 503
until all are ready.

Built-ins are trained as ``vfriend train`` trains: four synthesised takes (seed 0), the HMM
state count chosen by BIC among 20, 25, …, 40 (about 2–3 s a model on 2 cores);
``VFRIEND_BUILTIN_STATES`` fixes it instead.

With shared state (Redis: several API replicas, one shared data dir) a built-in that must be
built is built by the one replica that takes its build lock (:meth:`StateStore.try_lock`); the
others see its row ``training`` until it is ``ready``. Nothing is tidied at start then (another
replica may be writing a model file at that moment).
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.errors import InputError
from pipeline.mocap.sources import load_interactions_from
from pipeline.mocap.synth import synthesize
from pipeline.models.bundle import VERSION, ModelBundle, train_model

from .settings import Settings
from .store import ModelRow, StateStore, new_id

log = logging.getLogger("vfriend.models")

BUILTIN_SEED = 0
BUILTIN_TAKES = 4

#: With shared state: how long a replica holds the lock on building a built-in model, seconds
#: (a replica that dies while training leaves the model ``training`` until a start after that).
BUILD_LOCK_S = 600.0


@dataclass
class Training:
    """One training to run.

    model_id : the row it fills in. action : the action to train (None: the data's only one).
    synth_takes : train on this many synthesised takes of ``action``; None: on ``uploads``.
    uploads : ``(saved path, client's file name)`` of uploaded motion files (removed afterwards).
    seed : seed of the synthesiser and the HMMs. n_states : HMM states (None: by BIC).
    recipe : for a built-in model, the recipe its cache entry records.
    """

    model_id: str
    action: str | None
    seed: int
    n_states: int | None
    synth_takes: int | None = None
    uploads: list[tuple[Path, str]] = field(default_factory=list)
    recipe: dict | None = None


class ModelNotReady(RuntimeError):
    """The model exists but is still training, or its training failed."""


class UnknownModel(LookupError):
    """No model with that id."""


def builtin_id(action: str) -> str:
    return f"synth-{action}"


async def run_in_thread(function: Callable, *args, name: str = "vf-work"):
    """Await ``function(*args)`` run on a new daemon thread.

    Unlike :func:`asyncio.to_thread` it takes no slot of the loop's default executor (long
    trainings would starve short blocking calls there) and a server that stops does not wait
    for it: the work writes its result to a temporary file and renames it only when complete.
    """
    loop = asyncio.get_running_loop()
    future = loop.create_future()

    def deliver(setter, value) -> None:
        if not future.done():
            setter(value)

    def target() -> None:
        try:
            result = function(*args)
        except BaseException as exc:  # noqa: BLE001 - handed to the awaiting task
            outcome = (future.set_exception, exc)
        else:
            outcome = (future.set_result, result)
        try:
            loop.call_soon_threadsafe(deliver, *outcome)
        except RuntimeError:
            pass  # the loop is closed: the server stopped

    threading.Thread(target=target, name=name, daemon=True).start()
    return await future


class ModelRegistry:
    """Trains, stores, loads (with a small cache) and deletes models.

    Parameters
    ----------
    settings, store : the service's.
    cache_size : loaded bundles kept in memory, least recently used dropped first.
    """

    def __init__(self, settings: Settings, store: StateStore, cache_size: int = 8):
        self.settings, self.store = settings, store
        self._cache: OrderedDict[str, object] = OrderedDict()
        self._cache_lock = threading.Lock()
        self._cache_size = cache_size
        self._queue: asyncio.Queue[Training] = asyncio.Queue()
        self._worker: asyncio.Task | None = None

    def path(self, model_id: str) -> Path:
        return self.settings.models_dir / f"{model_id}.npz"

    def _recipe_path(self, model_id: str) -> Path:
        return self.settings.models_dir / f"{model_id}.json"

    def builtin_recipe(self, action: str) -> dict:
        """What a built-in model is built from; a cached file is reused only if its recipe is equal."""
        n_states = self.settings.builtin_states
        return {"action": action, "takes": BUILTIN_TAKES, "seed": BUILTIN_SEED,
                "n_states": "bic" if n_states is None else n_states, "bundle_version": VERSION}

    # --- lifecycle ----------------------------------------------------------------------------
    async def start(self) -> None:
        """Tidy what a previous process left, reuse cached built-ins, queue the missing ones."""
        self.settings.models_dir.mkdir(parents=True, exist_ok=True)
        if not self.store.shared:
            self.store.mark_training_failed()
            self._remove_orphan_files()
        self._worker = asyncio.create_task(self._train_worker(), name="model-trainer")
        for action in self.settings.builtin_models:
            model_id, recipe = builtin_id(action), self.builtin_recipe(action)
            row = self.store.model(model_id)
            cached = self._cache_entry(model_id)
            if cached.get("recipe") == recipe and self.path(model_id).is_file():
                if row is None:
                    self.store.add_model(model_id, f"{action} (synthesised)", action, f"synth:{action}", builtin=True)
                if row is None or row.state != "ready":
                    self.store.update_model(model_id, state="ready", error=None, action=action, meta=cached.get("meta") or recipe)
                continue
            if self.store.shared and not self.store.try_lock(f"build:{model_id}", BUILD_LOCK_S):
                continue  # another replica builds it
            if row is not None:
                self.store.delete_model(model_id)
            self.store.add_model(model_id, f"{action} (synthesised)", action, f"synth:{action}", builtin=True, meta=recipe)
            self._queue.put_nowait(Training(model_id, action, BUILTIN_SEED, self.settings.builtin_states,
                                            synth_takes=BUILTIN_TAKES, recipe=recipe))

    async def stop(self) -> None:
        if self._worker is not None:
            self._worker.cancel()
            await asyncio.gather(self._worker, return_exceptions=True)

    def _remove_orphan_files(self) -> None:
        """Half-written model files, and model files of no model (cached built-ins are kept: start() reuses them)."""
        known = {row.id for row in self.store.models()} | {builtin_id(a) for a in self.settings.builtin_models}
        for path in self.settings.models_dir.iterdir():
            if ".partial" in path.name or path.name.split(".", 1)[0] not in known:
                path.unlink(missing_ok=True)
        for row in self.store.models():
            if row.state == "ready" and not self.path(row.id).is_file():
                self.store.update_model(row.id, state="failed", error="the model file is missing from the data dir")

    def _cache_entry(self, model_id: str) -> dict:
        """A built-in's cache record ``{"recipe", "meta"}`` (empty if missing or unreadable)."""
        try:
            entry = json.loads(self._recipe_path(model_id).read_text())
        except (OSError, ValueError):
            return {}
        return entry if isinstance(entry, dict) else {}

    def builtin_states(self) -> dict[str, str]:
        """``{action: state}`` of the configured built-in models."""
        states = {}
        for action in self.settings.builtin_models:
            row = self.store.model(builtin_id(action))
            states[action] = row.state if row is not None else "missing"
        return states

    # --- creating -----------------------------------------------------------------------------
    def create_from_synth(self, action: str, takes: int, seed: int, n_states: int | None) -> ModelRow:
        """A model trained on ``takes`` synthesised takes of ``action`` (``n_states`` None: by BIC)."""
        model_id = new_id()
        row = self.store.add_model(model_id, f"{action} (synthesised, {takes} takes, seed {seed})", action, f"synth:{action}",
                                   meta={"takes": takes, "seed": seed, "n_states": "bic" if n_states is None else n_states})
        self._queue.put_nowait(Training(model_id, action, seed, n_states, synth_takes=takes))
        return row

    def create_from_files(self, files: list[Path], client_names: list[str], name: str, action: str | None,
                          seed: int, n_states: int | None) -> ModelRow:
        """A model trained on uploaded motion files (saved under service-chosen names; removed after training)."""
        model_id = new_id()
        row = self.store.add_model(model_id, name, action, "upload", meta={
            "seed": seed, "n_states": "bic" if n_states is None else n_states, "files": client_names})
        self._queue.put_nowait(Training(model_id, action, seed, n_states, uploads=list(zip(files, client_names))))
        return row

    # --- training -----------------------------------------------------------------------------
    async def _train_worker(self) -> None:
        while True:
            training = await self._queue.get()
            try:
                if self.store.model(training.model_id) is not None:  # not deleted while it waited
                    await self._train(training)
            finally:
                for path, _ in training.uploads:
                    path.unlink(missing_ok=True)

    async def _train(self, training: Training) -> None:
        model_id = training.model_id
        try:
            meta = await run_in_thread(self._train_blocking, training, name=f"vf-train-{model_id[:8]}")
        except InputError as exc:
            self.store.update_model(model_id, state="failed", error=_client_message(exc, training.uploads))
        except Exception as exc:  # noqa: BLE001 - a bad upload must not take down the server
            log.exception("training model %s failed", model_id)
            self.store.update_model(model_id, state="failed", error=f"internal error: {type(exc).__name__}: {exc}")
        else:
            row = self.store.model(model_id)
            if row is None:  # deleted during training
                self.path(model_id).unlink(missing_ok=True)
                return
            meta = {**row.meta, **meta}
            if training.recipe is not None:
                entry = {"recipe": training.recipe, "meta": meta}
                self._recipe_path(model_id).write_text(json.dumps(entry, indent=2) + "\n")
            self.store.update_model(model_id, state="ready", action=meta.get("action"), meta=meta, error=None)
            log.info("model %s is ready (%s)", model_id, meta.get("action"))

    def _train_blocking(self, training: Training) -> dict:
        """Load or synthesise the takes, train, save atomically (``<id>.partial.npz`` renamed); returns figures."""
        action = training.action
        if training.synth_takes is not None:
            interactions = synthesize(action, takes=training.synth_takes, seed=training.seed)
            source = f"synth:{action} takes={training.synth_takes} seed={training.seed}"
        else:
            interactions = load_interactions_from([str(path) for path, _ in training.uploads], action=action)
            source = "upload: " + ", ".join(name for _, name in training.uploads)
        if not interactions:
            raise InputError("file", "no two-person interactions found in the uploaded motion data")
        if action is not None:
            interactions = [i for i in interactions if i.label == action] or interactions
        labels = sorted({i.label for i in interactions})
        if len(labels) > 1:
            raise InputError("action", f"the data holds several actions ({', '.join(labels)}): choose one with 'action'")
        bundle = train_model(interactions, n_states=training.n_states, seed=training.seed, source=source)
        path = self.path(training.model_id)
        partial = path.with_name(f"{training.model_id}.partial.npz")
        bundle.save(partial)
        partial.replace(path)
        return {"action": bundle.action, "frames": int(sum(i.frames for i in interactions)), "takes": len(interactions),
                "n_states": bundle.n_states, "joints": len(bundle.joints), "fps": bundle.fps,
                "train_seconds": bundle.info.get("train_seconds")}

    # --- using --------------------------------------------------------------------------------
    def load(self, model_id: str):
        """The model bundle, loaded once and cached (blocking: call it off the event loop).

        Raises :class:`UnknownModel` or :class:`ModelNotReady`.
        """
        row = self.store.model(model_id)
        if row is None:
            raise UnknownModel(f"no model '{model_id}'")
        if row.state != "ready":
            raise ModelNotReady(f"model '{model_id}' is {row.state}" + (f": {row.error}" if row.error else ""))
        with self._cache_lock:
            if model_id in self._cache:
                self._cache.move_to_end(model_id)
                return self._cache[model_id]
        bundle = ModelBundle.load(self.path(model_id))
        with self._cache_lock:
            self._cache[model_id] = bundle
            while len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        return bundle

    async def delete(self, model_id: str) -> None:
        with self._cache_lock:
            self._cache.pop(model_id, None)
        self.store.delete_model(model_id)
        self.path(model_id).unlink(missing_ok=True)
        self._recipe_path(model_id).unlink(missing_ok=True)


def _client_message(exc: InputError, uploads: list[tuple[Path, str]]) -> str:
    """The error in the client's terms: its file names in place of the service's paths."""
    source = exc.source
    for path, client_name in uploads:
        if source == str(path) or source.endswith(path.name):
            source = client_name
    where = source if exc.line is None else f"{source}, line {exc.line}"
    return f"{where}: {exc.problem}"
