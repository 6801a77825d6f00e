"""Run cases x methods through a ``concurrent.futures`` executor, saving each run so a later compare re-uses it.

Each (case, method) run is keyed twice. Its estimate key hashes what the estimate depends on: the recordings
it reads (file SHA-256 or preset, seed and frames), the method, its resolved parameters and the code version
(the package version, the method's package and this runner); a learned run also its model's training key. Its
run key adds the scoring threshold and the scorer's source: when only those change, the saved estimate is
scored again without running the method. Training is a task of its own, shared by the cases that name the same
training recordings: ``OUT/models/METHOD-KEY.pt`` with a ``.json`` marker written last (and, until then, the
state after each epoch to continue an interrupted training from). A run's files live in ``OUT/runs/CASE/METHOD/``:
``estimate.h5``, ``score.json`` and ``run.json`` (written last, so a run is complete exactly when its
``run.json`` holds the current key). A compare submits only the runs whose key changed or that failed before;
an interrupted compare resumes.

Workers compute; the driver writes every file (atomically), so a remote Dask worker needs only the recordings
(and, for learned methods, a shared output folder for the trained models).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib
import inspect
import json
import logging
import multiprocessing
import signal
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

import handeye_opt
from handeye_opt import scoring
from handeye_opt.atomic import atomic_write, output_folder
from handeye_opt.errors import HandEyeError, MissingStreamError, UnknownMethodError, ValidationError
from handeye_opt.estimate import Estimate, load_estimate, save_estimate
from handeye_opt.methods import Method, available_methods
from handeye_opt.recording import Recording

from . import bounds
from .cases import Case, RecordingSpec, file_digest, warn_scored_on_training
from .config import CONFIG_NAME, CompareConfig, save_config

log = logging.getLogger(__name__)

RUN_SCHEMA_VERSION = 1
RUNS_DIR = "runs"
MODELS_DIR = "models"
Source = str  # "scene" | "calibration" | "training"


@dataclass(frozen=True)
class RunTask:
    """One (case, method) run as submitted to a worker (picklable)."""

    case: Case
    method: str
    method_cls: type[Method]
    params: Mapping[str, Any]
    source: Source
    key: str
    min_confidence: float
    train: TrainTask | None = None
    estimate_key: str = ""


@dataclass(frozen=True)
class TrainTask:
    """Training of one learned method on a set of recordings, shared by every case that names that set.

    The cases' scenes are the validation recordings: the history holds their reprojection error after
    every epoch (the paper's Figure 4b); they do not steer the training.
    """

    method: str
    method_cls: type[Method]
    training: tuple[RecordingSpec, ...]
    validation: tuple[RecordingSpec, ...]
    settings: Mapping[str, Any]
    key: str
    model_path: str


@dataclass
class RunOutcome:
    """What a worker returns: status ``ok`` / ``n/a`` / ``failed``, the estimate and its score."""

    case: str
    method: str
    key: str
    status: str
    reason: str = ""
    error: str = ""
    traceback: str = ""
    estimate: Estimate | None = None
    score: dict[str, Any] | None = None
    elapsed_s: float = 0.0
    details: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------- keys


@functools.lru_cache(maxsize=64)
def _source_digest(obj: Any) -> str:
    """Digest of the source file defining a module or class (cached per process)."""
    try:
        return hashlib.sha256(Path(inspect.getfile(obj)).read_bytes()).hexdigest()[:16]
    except (TypeError, OSError):
        return "unknown"


def _method_code_digest(method_cls: type[Method]) -> str:
    """Digest of the package holding the method's module (its solver lives beside it), or of the module alone."""
    package = method_cls.__module__.rpartition(".")[0]
    return _package_digest(package) if package else _source_digest(method_cls)


def code_version(method_cls: type[Method]) -> dict[str, str]:
    """The code an estimate depends on: the package version, the method's package and the runner's source."""
    return {
        "handeye_opt": handeye_opt.__version__,
        "method": _method_code_digest(method_cls),
        "runner": _source_digest(sys.modules[__name__]),
    }


def method_source(method_cls: type[Method], params: Mapping[str, Any] | None = None) -> Source:
    """Where a method runs: ``training`` (learned, no ``model`` given), ``calibration`` (board poses) or ``scene``."""
    if method_cls.needs_training and not (params or {}).get("model"):
        return "training"
    if "target" in method_cls.requires:
        return "calibration"
    return "scene"


@functools.lru_cache(maxsize=32)
def _package_digest(package: str) -> str:
    """Digest of every source file of an installed package (its code version; cached per process)."""
    try:
        folder = Path(importlib.import_module(package).__file__).parent
    except (ImportError, TypeError):
        return "absent"
    digest = hashlib.sha256()
    for path in sorted(folder.rglob("*.py")):
        digest.update(path.relative_to(folder).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _digest(payload: Mapping[str, Any]) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


def estimate_key(case: Case, method_cls: type[Method], params: Mapping[str, Any], train_key: str = "") -> str:
    """Hash of what an estimate depends on: the recordings this method reads here, method, params, model, code."""
    source = method_source(method_cls, params)
    recordings: dict[str, Any] = {"scene": case.scene.identity()}
    if source == "calibration" and case.calibration is not None:
        recordings["calibration"] = case.calibration.identity()
    if method_cls.needs_training and source == "scene":
        recordings["model"] = file_digest(params["model"], f"{method_cls.name} model")  # a given model: its bytes
    return _digest(
        {
            "recordings": recordings,
            "method": method_cls.name,
            "params": dict(params),
            "model": train_key if source == "training" else "",
            "code": code_version(method_cls),
            "schema": RUN_SCHEMA_VERSION,
        }
    )


def run_key(estimate: str, min_confidence: float) -> str:
    """Hash of what a run's score depends on: its estimate's key, the scoring threshold and the scorer's code."""
    return _digest({"estimate": estimate, "min_confidence": float(min_confidence), "scoring": _source_digest(scoring)})


def train_key(
    method_cls: type[Method],
    training: Sequence[RecordingSpec],
    validation: Sequence[RecordingSpec],
    settings: Mapping[str, Any],
) -> str:
    """Hash of what a trained model (and its history) depends on: data, settings, the learned package's code."""
    return _digest(
        {
            "method": method_cls.name,
            "training": [spec.identity() for spec in training],
            "validation": [spec.identity() for spec in validation],
            "settings": dict(settings),
            "code": {**code_version(method_cls), "learned": _package_digest("comparisons.learned")},
            "schema": RUN_SCHEMA_VERSION,
        }
    )


def bound_key(case: Case) -> str:
    """Hash of what the Cramer-Rao reference row of a case depends on."""
    return _digest({"scene": case.scene.identity(), "code": _source_digest(bounds), "schema": RUN_SCHEMA_VERSION})


# --------------------------------------------------------------------------- worker side


def calibrated_on_scene(calibration: Estimate, scene: Recording, label: str) -> Estimate:
    """The static hand-eye from a calibration session applied to every scene frame.

    The last ``T_cam_ecm`` of the calibration estimate (a static method's one answer) is repeated over
    the scene's ``N`` frames; its solve time is spread evenly over them (the batch convention).
    """
    n = scene.n_frames
    total_s = float(np.sum(calibration.latency_s))
    covariance = None
    if calibration.covariance is not None and np.isfinite(calibration.covariance[-1]).all():
        covariance = np.repeat(calibration.covariance[-1][None], n, axis=0)
    return Estimate(
        method=calibration.method,
        T_cam_ecm=np.repeat(calibration.T_cam_ecm[-1][None], n, axis=0),
        latency_s=np.full(n, total_s / n),
        online=False,
        covariance=covariance,
        recording=scene.name,
        params=dict(calibration.params),
        diagnostics={
            **calibration.diagnostics,
            "calibrated_on": calibration.recording or label,
            "calibration_frames": calibration.n_frames,
            "solve_s": total_s,
        },
    )


def execute_training(task: TrainTask, progress: bool = False) -> dict[str, Any]:
    """Train a learned method and write its model to ``task.model_path`` (a folder every worker shares).

    ``progress`` shows the training's own bar (steps, loss terms, validation error) on stderr.

    The training state is kept after every epoch in ``MODEL.pt.state``
    (:func:`~comparisons.learned.resume.state_path`), and a training interrupted before its marker was
    written continues from it; the driver removes it once the marker is written. Returns
    ``{"status": "ok", "history": ..., "resumed": bool}`` (per-epoch ``loss``, ``val_px`` on the
    validation scenes, ``val_px_nominal``, ``train_s``), or ``n/a`` with the reason / ``failed`` with the
    error. Raises nothing but an interrupt.
    """
    try:
        from comparisons.learned import CheckpointError, TrainConfig, train
        from comparisons.learned.resume import state_path

        training = [spec.load() for spec in task.training]
        for spec, recording in zip(task.training, training, strict=True):
            recording.require(*task.method_cls.requires, by=f"training {task.method} on {spec.label}")
        validation = [spec.load() for spec in task.validation]
        config = TrainConfig(method=task.method_cls.name).with_overrides(dict(task.settings))
        state = state_path(task.model_path)
        resumed = state.is_file()
        try:
            model = train(config, training, validation, progress=progress, state=state, resume=resumed)
        except CheckpointError as exc:  # a state this training cannot continue (damaged, older version)
            log.warning("training %s from the start: %s", task.method, exc)
            model = train(config, training, validation, progress=progress, state=state)
            resumed = False
        model.save(task.model_path)
        keep = ("loss", "z", "proj", "diff", "val_px", "val_px_nominal", "train_s", "windows")
        history = {key: model.history[key] for key in keep if key in model.history}
        return {"status": "ok", "key": task.key, "history": history, "resumed": resumed}
    except MissingStreamError as exc:
        return {"status": "n/a", "key": task.key, "reason": str(exc)}
    except Exception as exc:  # reported on every run that needed this model
        # the training numbers its recordings and names them by their internal name: give the case's labels
        labels = "; ".join(
            f"{role} {', '.join(f'{i + 1} = {spec.label}' for i, spec in enumerate(specs))}"
            for role, specs in (("training", task.training), ("validation", task.validation))
            if specs
        )
        return {
            "status": "failed",
            "key": task.key,
            "error": f"{type(exc).__name__}: {exc} (recordings: {labels})",
            "traceback": traceback.format_exc(),
        }


def execute(task: RunTask) -> RunOutcome:
    """Run one task: solve (on the calibration session, or with the trained model, if so), then score on the scene.

    A :class:`MissingStreamError` (the case lacks what the method needs) gives ``n/a`` with the reason;
    any other exception gives ``failed`` with the error and traceback. Nothing is raised.
    """
    start = time.perf_counter()
    details: dict[str, Any] = {"source": task.source}
    outcome = RunOutcome(task.case.name, task.method, task.key, "failed", details=details)
    try:
        scene = task.case.scene.load()
        method = task.method_cls()
        params = dict(task.params)
        if task.source == "calibration":
            calibration = task.case.calibration.load()
            details["calibrated_on"] = task.case.calibration.label
            estimate = calibrated_on_scene(method.solve(calibration, **params), scene, task.case.calibration.label)
        elif task.source == "training":
            details["trained_on"] = [spec.label for spec in task.train.training]
            details["model"] = params["model"] = task.train.model_path
            estimate = method.solve(scene, **params)
        else:
            estimate = method.solve(scene, **params)
        warnings = estimate.diagnostics.get("warnings")
        if warnings:  # a method's own (a moved board, another camera than the model's): shown in report.md
            details["warnings"] = [str(w) for w in warnings]
        result = scoring.score(estimate, scene, min_confidence=task.min_confidence)
        outcome.status, outcome.estimate, outcome.score = "ok", estimate, result.to_dict()
    except MissingStreamError as exc:
        outcome.status, outcome.reason = "n/a", str(exc)
    except Exception as exc:  # a failed run is reported, never stops the others
        outcome.error = f"{type(exc).__name__}: {exc}"
        outcome.traceback = traceback.format_exc()
    outcome.elapsed_s = time.perf_counter() - start
    return outcome


def execute_rescore(task: RunTask, estimate: Estimate, details: Mapping[str, Any]) -> RunOutcome:
    """Score a saved estimate again (the threshold or the scorer changed, the estimate did not)."""
    start = time.perf_counter()
    outcome = RunOutcome(task.case.name, task.method, task.key, "failed", details=dict(details))
    try:
        result = scoring.score(estimate, task.case.scene.load(), min_confidence=task.min_confidence)
        outcome.status, outcome.score = "ok", result.to_dict()
    except Exception as exc:  # reported like any failed run
        outcome.error = f"{type(exc).__name__}: {exc}"
        outcome.traceback = traceback.format_exc()
    outcome.elapsed_s = time.perf_counter() - start
    return outcome


def execute_bound(case: Case, key: str) -> dict[str, Any]:
    """The case's Cramer-Rao reference row (``{"status": "ok", ...}`` or ``n/a`` with the reason)."""
    try:
        return {"status": "ok", "key": key, **bounds.case_bound(case.scene.load())}
    except (MissingStreamError, ValidationError) as exc:
        return {"status": "n/a", "key": key, "reason": str(exc)}
    except Exception as exc:
        return {"status": "failed", "key": key, "error": f"{type(exc).__name__}: {exc}"}


# --------------------------------------------------------------------------- files


def run_dir(out_dir: Path, case: str, method: str) -> Path:
    return Path(out_dir) / RUNS_DIR / case / method


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    """Write ``data`` as indented JSON, atomically (NumPy values as plain ones, NaN as ``NaN``)."""
    with atomic_write(path, suffix=".json") as tmp:
        tmp.write_text(json.dumps(_jsonable(data), indent=2, allow_nan=True), encoding="utf-8")


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def read_json(path: Path) -> dict[str, Any] | None:
    """A JSON file's content, or None if absent or unreadable (an interrupted write leaves no target)."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None


def save_outcome(
    out_dir: Path, task: RunTask, outcome: RunOutcome, trained: Mapping[str, Mapping[str, Any]] | None = None
) -> dict[str, Any]:
    """Write a run's estimate, score and ``run.json`` (last); returns the run record.

    A learned run's record also holds its model's training history (from ``trained``, by training key).
    """
    folder = run_dir(out_dir, task.case.name, task.method)
    record: dict[str, Any] = {
        "schema_version": RUN_SCHEMA_VERSION,
        "key": task.key,
        "estimate_key": task.estimate_key,
        "case": task.case.name,
        "dataset": task.case.dataset,
        "method": task.method,
        "base_method": task.method_cls.name,
        "family": getattr(task.method_cls, "family", ""),
        "online": bool(task.method_cls.online),
        "params": dict(task.params),
        "status": outcome.status,
        "reason": outcome.reason,
        "error": outcome.error,
        "elapsed_s": outcome.elapsed_s,
        **outcome.details,
    }
    if task.train is not None and trained and task.train.key in trained:
        record["training_history"] = trained[task.train.key].get("history", {})
    if outcome.status == "ok":
        if outcome.estimate is not None:  # a re-scored run keeps its saved estimate
            save_estimate(outcome.estimate, folder / "estimate.h5")
        write_json(folder / "score.json", outcome.score)
        record.update(estimate_file="estimate.h5", score_file="score.json", causal=bool(outcome.score["causal"]))
    if outcome.traceback:
        with atomic_write(folder / "error.txt", suffix=".txt") as tmp:
            tmp.write_text(outcome.traceback, encoding="utf-8")
    write_json(folder / "run.json", record)
    if outcome.status == "ok":
        record.update(score=outcome.score, folder=str(folder))
    return record


def load_record(out_dir: Path, case: str, method: str) -> dict[str, Any] | None:
    """A saved run record with its score attached (``record["score"]`` the dict), or None."""
    folder = run_dir(out_dir, case, method)
    record = read_json(folder / "run.json")
    if record is None:
        return None
    if record.get("status") == "ok":
        score = read_json(folder / "score.json")
        if score is None or not (folder / "estimate.h5").exists():
            return None
        record["score"] = score
        record["folder"] = str(folder)
    return record


def load_run_estimate(out_dir: Path, case: str, method: str) -> Estimate:
    """The saved estimate of a run."""
    return load_estimate(run_dir(out_dir, case, method) / "estimate.h5")


def _reusable(record: dict[str, Any] | None, key: str) -> bool:
    return record is not None and record.get("key") == key and record.get("status") in ("ok", "n/a")


# --------------------------------------------------------------------------- planning and driving


def resolve_methods(
    config: CompareConfig, registry: Mapping[str, type[Method]] | None = None
) -> dict[str, type[Method]]:
    """The methods to run by name (variants under their labels): those the config names, else every one.

    Raises UnknownMethodError for an unknown name (in ``methods``, ``params``, ``training`` or a variant's
    method) and ValidationError for a variant label that shadows a registered method.
    """
    registry = dict(available_methods() if registry is None else registry)
    known = ", ".join(registry) or "none"
    for label, base in config.variants.items():
        if label in registry:
            raise ValidationError(f"variant {label!r} has the name of a registered method; choose another label")
        if base not in registry:
            raise UnknownMethodError(f"variant {label!r}: unknown method {base!r}; available methods: {known}")
    everything = registry | {label: registry[base] for label, base in config.variants.items()}
    named = sorted((set(config.params) | set(config.training)) - set(everything))
    if named:
        raise UnknownMethodError(f"parameters given for unknown method {named[0]!r}; available methods: {known}")
    untrained = sorted(m for m in config.training if not everything[m].needs_training)
    if untrained:
        learned = ", ".join(m for m, cls in everything.items() if cls.needs_training) or "none registered"
        raise ValidationError(
            f"training settings given for {untrained[0]!r} (--train-set {untrained[0]}.KEY), which is not a learned "
            f"method; they apply to the learned methods only ({learned})"
        )
    if config.methods is None:
        return everything
    missing = [m for m in config.methods if m not in everything]
    if missing:
        raise UnknownMethodError(f"unknown method {missing[0]!r}; available methods: {known}")
    unknown_params = sorted((set(config.params) | set(config.training)) - set(config.methods))
    if unknown_params:
        raise ValidationError(f"parameters given for {unknown_params[0]!r}, which is not among the methods compared")
    return {m: everything[m] for m in config.methods}


def plan(config: CompareConfig, out_dir: Path, registry: Mapping[str, type[Method]] | None = None) -> list[RunTask]:
    """Every (case, method) task with its resolved parameters, key and (learned methods) training task."""
    methods = resolve_methods(config, registry)
    trainings: dict[tuple[str, tuple[RecordingSpec, ...]], TrainTask] = {}
    for name, cls in methods.items():
        if method_source(cls, cls().resolve_params(config.params.get(name, {}))) != "training":
            if name in config.training:  # a learned method given its model
                raise ValidationError(
                    f"training settings for {name!r} (--train-set {name}.KEY) would be ignored: its model is given "
                    f"(--param {name}.model); drop one of them"
                )
            continue
        settings = dict(config.training.get(name, {}))
        _check_training_settings(name, cls.name, settings)
        for spec_set in dict.fromkeys(c.training for c in config.cases if c.training):
            validation = tuple(dict.fromkeys(c.scene for c in config.cases if c.training == spec_set))
            key = train_key(cls, spec_set, validation, settings)
            path = Path(out_dir).resolve() / MODELS_DIR / f"{name}-{key[:12]}.pt"
            trainings[(name, spec_set)] = TrainTask(name, cls, spec_set, validation, settings, key, str(path))
    if trainings:
        warn_scored_on_training(config.cases)
    if not trainings and any(c.training for c in config.cases):
        raise ValidationError(
            "the cases' training recordings (--train) would be unused: no method compared is trained here (a "
            "learned method given its model is not); drop --train, or compare a learned method without a model"
        )
    tasks = []
    for case in config.cases:
        for name, cls in methods.items():
            params = cls().resolve_params(config.params.get(name, {}))
            train = trainings.get((name, case.training))
            estimate = estimate_key(case, cls, params, train.key if train else "")
            key = run_key(estimate, config.min_confidence)
            source = method_source(cls, params)
            tasks.append(RunTask(case, name, cls, params, source, key, config.min_confidence, train, estimate))
    return tasks


def _check_training_settings(label: str, method: str, settings: Mapping[str, Any]) -> None:
    """Raise ParameterError now, not in every worker, for a bad training setting of a learned method."""
    try:
        from comparisons.learned import TrainConfig
    except ImportError:
        return  # the method's own package is absent: its runs will report it
    TrainConfig(method=method).with_overrides(dict(settings), option=f"--train-set {label}.")


def _model_ready(train: TrainTask) -> dict[str, Any] | None:
    """The saved training result if its model is complete for this key (marker JSON written last)."""
    marker = read_json(Path(train.model_path).with_suffix(".json"))
    if marker and marker.get("key") == train.key and marker.get("status") == "ok" and Path(train.model_path).exists():
        return marker
    return None


def _precheck(task: RunTask) -> RunOutcome | None:
    """n/a without loading anything: a calibrating method without a session, a learned one without data."""
    if task.source == "calibration" and task.case.calibration is None:
        reason = (
            f"method {task.method} calibrates on a calibration session (stream 'target'), which this case "
            "lacks; add calibration = { path = FILE } to the case"
        )
        return RunOutcome(task.case.name, task.method, task.key, "n/a", reason=reason, details={"source": task.source})
    if task.source == "training" and not task.case.training:
        reason = (
            f"method {task.method} is trained first, and this case names no training recordings; add them "
            f"(--train REC.h5, or training = [{{ path = FILE }}] in the case of a comparison file), or give a model: "
            f"--param {task.method}.model=MODEL.pt"
        )
        return RunOutcome(task.case.name, task.method, task.key, "n/a", reason=reason, details={"source": task.source})
    return None


class InlineExecutor(Executor):
    """Runs each task in the calling thread as it is submitted (``workers=1``).

    So Ctrl-C stops the task itself: a worker thread would have gone on to the end of a long solve or
    training, holding up the exit, and its result would not have been saved. Only ``Exception`` s are
    kept in the future; an interrupt propagates from :meth:`submit`.
    """

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        """Call ``fn(*args, **kwargs)`` now; return a finished future holding its result or exception."""
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as exc:
            future.set_exception(exc)
        return future


def _idle_workers_ignore_interrupts() -> None:
    """Process-pool initializer. Ctrl-C reaches every process of the group: a worker waiting for a task
    printed a traceback from its queue. Now only a worker in a task is interrupted (:func:`interruptible`).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def interruptible(function: Callable[..., Any], *args: Any) -> Any:
    """``function(*args)`` in a pool worker, with Ctrl-C raising KeyboardInterrupt while it runs."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return function(*args)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def make_executor(workers: int = 1, dask: str | None = None) -> Iterator[Executor]:
    """An executor: in the calling thread (``workers=1``), a process pool, or a Dask cluster's executor.

    ``dask`` is a scheduler address (``tcp://host:8786``) or ``"local"`` to start a LocalCluster of
    ``workers`` single-threaded worker processes for the duration.
    """
    if dask:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ValidationError("--dask needs the optional extra: pip install 'handeye-opt[dask]'") from None
        cluster = None
        if dask == "local":
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        else:
            try:
                client = Client(dask, timeout=30)
            except OSError as exc:
                raise ValidationError(f"--dask {dask}: cannot reach the scheduler ({exc})") from None
        try:
            yield client.get_executor()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    else:
        if workers > 1:
            context = multiprocessing.get_context("forkserver")
            context.set_forkserver_preload([__name__])  # workers fork with the solvers' imports done
            pool: Executor = ProcessPoolExecutor(
                workers, mp_context=context, initializer=_idle_workers_ignore_interrupts
            )
        else:
            pool = InlineExecutor()
        try:
            yield pool
        except BaseException:  # interrupted: drop the queued runs, do not wait for the running ones
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)


@dataclass
class RunSummary:
    """What a compare did: every run record (saved or re-used), the bounds, and the counts."""

    records: list[dict[str, Any]]
    bounds: dict[str, dict[str, Any]]
    executed: int
    reused: int
    not_applicable: int = 0
    rescored: int = 0

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.records if r["status"] == "failed"]


def run_all(
    config: CompareConfig,
    out_dir: str | Path,
    *,
    registry: Mapping[str, type[Method]] | None = None,
    progress: bool = True,
) -> RunSummary:
    """Run (or re-use) every (case, method) of ``config`` into ``out_dir``; never raises for a failed run.

    Parameters
    ----------
    config : CompareConfig
    out_dir : path
        Output folder; ``compare.toml`` is written into it first.
    registry : mapping of name to Method class, optional
        Methods to choose from (default: the registered ones).
    progress : bool
        Show a progress bar over the runs on stderr.
    """
    out = Path(out_dir)
    tasks = plan(config, out, registry)  # a bad configuration fails here, before anything is written
    output_folder(out)
    save_config(config, out / CONFIG_NAME)
    records: dict[tuple[str, str], dict[str, Any]] = {}
    todo: list[RunTask] = []
    rescore: list[tuple[RunTask, Estimate, dict[str, Any]]] = []
    prechecked = reused_na = 0
    for task in tasks:
        saved = load_record(out, task.case.name, task.method)
        if _reusable(saved, task.key):
            records[(task.case.name, task.method)] = saved
            reused_na += saved["status"] == "n/a"  # counted as n/a, not as a re-used result
            continue
        if saved is not None and saved.get("status") == "ok" and saved.get("estimate_key") == task.estimate_key:
            keep = ("source", "calibrated_on", "trained_on", "model", "training_history", "warnings")
            details = {k: saved[k] for k in keep if k in saved} | {"rescored": True}
            rescore.append((task, load_run_estimate(out, task.case.name, task.method), details))
            continue
        pre = _precheck(task)
        if pre is not None:
            records[(task.case.name, task.method)] = save_outcome(out, task, pre)
            prechecked += 1
            continue
        todo.append(task)
    bound_todo = []
    case_bounds: dict[str, dict[str, Any]] = {}
    for case in config.cases:
        key = bound_key(case)
        saved = read_json(out / RUNS_DIR / case.name / "crb.json")
        if saved is not None and saved.get("key") == key and saved.get("status") != "failed":
            case_bounds[case.name] = saved
        else:
            bound_todo.append((case, key))
    not_applicable = prechecked + reused_na
    reused = len(tasks) - len(todo) - not_applicable - len(rescore)
    log.info("compare: %d runs, %d to execute, %d re-used", len(tasks), len(todo), reused)
    trained: dict[str, dict[str, Any]] = {}
    waiting: dict[str, list[RunTask]] = {}
    ready: list[RunTask] = []
    for task in todo:
        if task.train is None:
            ready.append(task)
            continue
        marker = trained.get(task.train.key) or _model_ready(task.train)
        if marker is not None:
            trained[task.train.key] = marker
            ready.append(task)
        else:
            waiting.setdefault(task.train.key, []).append(task)
    train_todo = {t.train.key: t.train for tasks_ in waiting.values() for t in tasks_}
    if todo or bound_todo or rescore:
        with make_executor(config.workers, config.dask) as executor:
            pending: dict[Future, Any] = {}
            # the in-process executor is given one task at a time, which it runs as it is given: its result
            # is saved before the next starts, and a run never shares the interpreter with the saving and
            # scoring of the one before (which inflated gtsam-window's median per-frame latency to 1.07-1.09
            # ms in `compare`, against 0.62-0.70 ms alone on glove-suturing)
            one_at_a_time = config.workers <= 1 and not config.dask
            queued: deque[tuple[Callable[..., Any], tuple[Any, ...], Any]] = deque()

            def submit_queued() -> None:
                while queued and not (one_at_a_time and pending):
                    function, args, item = queued.popleft()
                    if one_at_a_time:  # it runs now, and the bar says what it is waiting for
                        bar.set_postfix_str(_running(item))
                    if isinstance(executor, ProcessPoolExecutor):
                        args, function = (function, *args), interruptible
                    pending[executor.submit(function, *args)] = item

            def queue_runs(batch: list[RunTask]) -> None:
                queued.extend((execute, (task,), task) for task in batch)

            # trainings first: they are the long pole, and their runs wait for them
            # in-process, the training shows its own bar under the compare's
            training = functools.partial(execute_training, progress=progress and one_at_a_time)
            queued.extend((training, (train,), train) for train in train_todo.values())
            queue_runs(ready)
            queued.extend((execute_rescore, item, item[0]) for item in rescore)
            queued.extend((execute_bound, (case, key), (case, key)) for case, key in bound_todo)
            total = len(todo) + len(rescore) + len(bound_todo) + len(train_todo)
            bar = tqdm(total=total, desc="compare", unit="run", file=sys.stderr, disable=not progress)
            try:
                submit_queued()
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    # save every finished result before acting on an interrupt raised inside a worker
                    interrupts = [f for f in done if isinstance(f.exception(), KeyboardInterrupt)]
                    if interrupts:
                        done = [f for f in done if f not in interrupts]
                    for future in done:
                        item = pending.pop(future)
                        if isinstance(item, RunTask):
                            outcome = _outcome_of(future, item)
                            records[(item.case.name, item.method)] = save_outcome(out, item, outcome, trained)
                            bar.set_postfix_str(f"{item.method} on {item.case.name}: {outcome.status}", refresh=False)
                            if outcome.status == "failed":
                                log.warning("%s on %s failed: %s", item.method, item.case.name, outcome.error)
                        elif isinstance(item, TrainTask):
                            result = _result_of(future, item.key)
                            write_json(Path(item.model_path).with_suffix(".json"), result)
                            bar.set_postfix_str(f"training {item.method}: {result['status']}", refresh=False)
                            if result["status"] == "ok":
                                _training_done(item, result)
                                trained[item.key] = result
                                queue_runs(waiting.pop(item.key))
                            else:
                                for task in waiting.pop(item.key):
                                    outcome = _untrained(task, result)
                                    records[(task.case.name, task.method)] = save_outcome(out, task, outcome)
                                    bar.update()
                        else:
                            case, key = item
                            result = _result_of(future, key)
                            write_json(out / RUNS_DIR / case.name / "crb.json", result)
                            case_bounds[case.name] = result
                        bar.update()
                    if interrupts:
                        raise KeyboardInterrupt
                    submit_queued()
            except BaseException:
                for future in pending:
                    future.cancel()
                raise
            finally:
                bar.close()
    ordered = [records[(t.case.name, t.method)] for t in tasks]
    return RunSummary(
        ordered, case_bounds, executed=len(todo), reused=reused, not_applicable=not_applicable, rescored=len(rescore)
    )


def _running(item: RunTask | TrainTask | tuple[Case, str]) -> str:
    """What a task is, for the progress bar while it runs."""
    if isinstance(item, RunTask):
        return f"running {item.method} on {item.case.name}"
    if isinstance(item, TrainTask):
        return f"training {item.method}"
    return f"Cramer-Rao bound of {item[0].name}"


def _training_done(train: TrainTask, result: Mapping[str, Any]) -> None:
    """With the model's marker written, its training state is no longer needed to resume."""
    from comparisons.learned.resume import state_path

    state_path(train.model_path).unlink(missing_ok=True)
    if result.get("resumed"):
        log.info("training %s continued from the state an interrupted compare left", train.method)


def _untrained(task: RunTask, result: Mapping[str, Any]) -> RunOutcome:
    """The outcome of a run whose model could not be trained: n/a (missing streams) or failed."""
    outcome = RunOutcome(task.case.name, task.method, task.key, result["status"], details={"source": task.source})
    if result["status"] == "n/a":
        outcome.reason = result["reason"]
    else:
        outcome.error = f"training failed: {result.get('error', '')}"
        outcome.traceback = result.get("traceback", "")
    return outcome


def _outcome_of(future: Future, task: RunTask) -> RunOutcome:
    try:
        return future.result()
    except Exception as exc:  # the worker itself died (out of memory, killed, unpicklable result)
        return RunOutcome(task.case.name, task.method, task.key, "failed", error=f"{type(exc).__name__}: {exc}")


def _result_of(future: Future, key: str) -> dict[str, Any]:
    try:
        return future.result()
    except Exception as exc:
        return {"status": "failed", "key": key, "error": f"{type(exc).__name__}: {exc}"}


def saved_records(out_dir: str | Path, config: CompareConfig) -> RunSummary:
    """The run records and bounds saved in ``out_dir`` for ``config``'s cases (re-tabulating, no running).

    Raises
    ------
    HandEyeError
        If nothing was saved there.
    """
    out = Path(out_dir)
    records = []
    for case in config.cases:
        folder = out / RUNS_DIR / case.name
        if not folder.is_dir():
            continue
        for method_dir in sorted(p for p in folder.iterdir() if p.is_dir()):
            if config.methods is not None and method_dir.name not in config.methods:
                continue
            record = load_record(out, case.name, method_dir.name)
            if record is not None:
                records.append(record)
    if not records:
        raise HandEyeError(f"{out}: no saved runs for these cases; run `handeye-opt compare ... --out {out}` first")
    case_bounds = {c.name: b for c in config.cases if (b := read_json(out / RUNS_DIR / c.name / "crb.json"))}
    not_applicable = sum(r["status"] == "n/a" for r in records)
    return RunSummary(
        records, case_bounds, executed=0, reused=len(records) - not_applicable, not_applicable=not_applicable
    )
