"""Model registry: built-in synthesised models, trained uploads, their files and their state.

Built-in models (one per action of :attr:`Settings.builtin_models`) are trained from the
procedural synthesiser on first start, in the background, and cached under the data dir: a
restart reuses them. Uploaded motion files are trained the same way as a background task.
"""

from __future__ import annotations

import asyncio
import logging
from collections import OrderedDict
from pathlib import Path

from pipeline.errors import InputError

from .settings import Settings
from .store import ModelRow, Store, new_id

log = logging.getLogger("vfriend.models")

BUILTIN_SEED = 0
BUILTIN_TAKES = 4


class ModelNotReady(RuntimeError):
    pass


class ModelRegistry:
    def __init__(self, settings: Settings, store: Store, cache_size: int = 8):
        self.settings, self.store = settings, store
        self._cache: OrderedDict[str, object] = OrderedDict()
        self._cache_size = cache_size
        self._tasks: set[asyncio.Task] = set()

    def path(self, model_id: str) -> Path:
        return self.settings.models_dir / f"{model_id}.npz"

    async def start(self) -> None:
        """Mark trainings a previous process left unfinished, and build missing built-in models."""
        self.settings.models_dir.mkdir(parents=True, exist_ok=True)
        self.store.mark_training_failed()
        for action in self.settings.builtin_models:
            model_id = f"synth-{action}"
            row = self.store.model(model_id)
            if row is not None and row.state == "ready" and self.path(model_id).exists():
                continue
            if row is not None:
                self.store.delete_model(model_id)
            self.store.add_model(model_id, f"{action} (synthesised)", action, f"synth:{action}", builtin=True,
                                 meta={"takes": BUILTIN_TAKES, "seed": BUILTIN_SEED})
            self._spawn(self._train(model_id, [f"synth:{action}"], action=action, takes=BUILTIN_TAKES, seed=BUILTIN_SEED))

    async def stop(self) -> None:
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)

    @property
    def ready(self) -> bool:
        """True once every built-in model can be used."""
        return all(
            (row := self.store.model(f"synth-{a}")) is not None and row.state == "ready" for a in self.settings.builtin_models
        )

    def _spawn(self, coroutine) -> None:
        task = asyncio.create_task(coroutine)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    def create_from_synth(self, action: str, takes: int, seed: int) -> ModelRow:
        model_id = new_id()
        row = self.store.add_model(model_id, f"{action} (synthesised, seed {seed})", action, f"synth:{action}",
                                   meta={"takes": takes, "seed": seed})
        self._spawn(self._train(model_id, [f"synth:{action}"], action=action, takes=takes, seed=seed))
        return row

    def create_from_files(self, files: list[Path], name: str, action: str | None, seed: int) -> ModelRow:
        model_id = new_id()
        row = self.store.add_model(model_id, name, action, "upload", meta={"seed": seed})
        self._spawn(self._train(model_id, [str(f) for f in files], action=action, seed=seed, cleanup=files))
        return row

    async def _train(self, model_id: str, sources: list[str], action: str | None, seed: int,
                     takes: int | None = None, cleanup: list[Path] | None = None) -> None:
        try:
            meta = await asyncio.to_thread(self._train_blocking, model_id, sources, action, seed, takes)
        except asyncio.CancelledError:
            self.store.update_model(model_id, state="failed", error="training was cancelled")
            raise
        except InputError as exc:
            self.store.update_model(model_id, state="failed", error=str(exc))
        except Exception as exc:  # noqa: BLE001 - a bad upload must not take down the server
            log.exception("training model %s failed", model_id)
            self.store.update_model(model_id, state="failed", error=f"internal error: {type(exc).__name__}: {exc}")
        else:
            row = self.store.model(model_id)
            if row is not None:
                self.store.update_model(model_id, state="ready", action=meta.get("action"), meta={**row.meta, **meta})
        finally:
            for path in cleanup or []:
                path.unlink(missing_ok=True)

    def _train_blocking(self, model_id: str, sources: list[str], action: str | None, seed: int, takes: int | None) -> dict:
        from pipeline.mocap.sources import load_interactions_from
        from pipeline.mocap.synth import synthesize
        from pipeline.models.bundle import train_model

        if takes is not None and sources[0].startswith("synth:"):
            interactions = synthesize(sources[0].split(":", 1)[1], takes=takes, seed=seed)
        else:
            interactions = load_interactions_from(sources, action=action)
        if not interactions:
            raise InputError("file", "no interactions found in the uploaded motion data")
        labels = sorted({i.label for i in interactions})
        if len(labels) > 1:
            raise InputError("action", f"the data holds several actions ({', '.join(labels)}): choose one with 'action'")
        bundle = train_model(interactions, seed=seed)
        path = self.path(model_id)
        tmp = path.with_suffix(".partial.npz")
        bundle.save(tmp)
        tmp.replace(path)
        return {"action": labels[0], "frames": int(sum(i.frames for i in interactions)), "takes": len(interactions),
                "joints": list(interactions[0].joints)}

    def load(self, model_id: str):
        """The model bundle, loaded once and cached. Raises :class:`ModelNotReady` or :class:`InputError`."""
        from pipeline.models.bundle import ModelBundle

        row = self.store.model(model_id)
        if row is None:
            raise InputError("model", f"unknown model '{model_id}'")
        if row.state != "ready":
            raise ModelNotReady(f"model '{model_id}' is {row.state}" + (f": {row.error}" if row.error else ""))
        if model_id in self._cache:
            self._cache.move_to_end(model_id)
            return self._cache[model_id]
        bundle = ModelBundle.load(self.path(model_id))
        self._cache[model_id] = bundle
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return bundle

    async def delete(self, model_id: str) -> None:
        self._cache.pop(model_id, None)
        self.store.delete_model(model_id)
        self.path(model_id).unlink(missing_ok=True)
