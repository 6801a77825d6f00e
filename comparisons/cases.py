"""Comparison cases: a scene recording, optionally a calibration session and training recordings, named reproducibly.

A :class:`RecordingSpec` names one recording either by file or by simulator preset, seed and frame count,
optionally cut to frames ``start:stop`` (a training or validation split). A :class:`Case` groups the
scene every method is scored on with the recordings some methods learn from first:

- methods that require the ``target`` stream (AX=XB, board-based RCM solvers) calibrate on the case's
  ``calibration`` session; their static ``T_cam_ecm`` is then applied to every scene frame;
- methods with ``needs_training`` are trained on the case's ``training`` recordings;
- every other method runs on the scene itself.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import logging
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from handeye_opt.errors import ValidationError
from handeye_opt.recording import Recording
from handeye_opt.recording_io import load_recording

logger = logging.getLogger(__name__)

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


def check_name(name: str, what: str) -> str:
    """Return ``name`` if it is usable as a folder name (letters, digits, ``_.+-``); else ValidationError."""
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise ValidationError(f"{what} {name!r}: use letters, digits and _ . + - only (it names output folders)")
    return name


@functools.lru_cache(maxsize=256)
def _file_digest(path: str, size: int, mtime_ns: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def file_digest(path: str | os.PathLike, what: str = "recording") -> str:
    """SHA-256 of a file's bytes (cached by path, size and modification time); errors call the file ``what``."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise ValidationError(f"{what} {str(p)!r}: cannot be read ({exc.strerror}); check the path") from None
    if p.is_dir():
        raise ValidationError(f"{what} {str(p)!r} is a folder, not a file; pass the file's path")
    return _file_digest(str(p.resolve()), st.st_size, st.st_mtime_ns)


@dataclass(frozen=True)
class RecordingSpec:
    """One recording, by file or by simulator preset.

    Parameters
    ----------
    path : str, optional
        A recording file (``.h5``). Exactly one of ``path`` and ``preset`` is given.
    preset : str, optional
        Simulator preset (``handeye_opt.sim.simulate(preset, frames, seed)``).
    seed : int
        Simulator seed (presets only).
    frames : int, optional
        Frames to simulate (presets; default the preset's own, the view count for calibration sessions).
    images : bool
        Render the video frames (presets; learned methods need them).
    overrides : tuple of str
        Simulator ``key.sub=value`` assignments (presets), e.g. ``detector.sigma_px=4``.
    start, stop : int, optional
        Keep frames ``start:stop`` only (a split); ``None`` keeps all.
    rig_of : str, optional
        With a calibration preset: the scene preset whose rig, camera and true hand-eye the session
        uses (``handeye_opt.sim.calibration_of_scene``), so its answer can be scored on that scene.
    """

    path: str | None = None
    preset: str | None = None
    seed: int = 0
    frames: int | None = None
    images: bool = False
    overrides: tuple[str, ...] = ()
    start: int | None = None
    stop: int | None = None
    rig_of: str | None = None

    def __post_init__(self) -> None:
        if (self.path is None) == (self.preset is None):
            raise ValidationError("a recording is named by exactly one of path = FILE or preset = NAME")
        object.__setattr__(self, "overrides", tuple(self.overrides))
        if self.preset is not None and self.frames is not None and int(self.frames) < 1:
            raise ValidationError(f"preset {self.preset!r}: frames = {self.frames}; give frames = N with N >= 1")
        if self.path is not None and (
            self.images or self.overrides or self.frames is not None or self.seed or self.rig_of
        ):
            raise ValidationError(f"recording {self.path!r}: seed, frames, images and overrides apply to presets only")
        for name in ("start", "stop"):
            value = getattr(self, name)
            if value is not None and int(value) < 0:
                raise ValidationError(f"recording split {name} = {value}: must be >= 0")
        if self.start is not None and self.stop is not None and int(self.stop) <= int(self.start):
            raise ValidationError(f"recording split {self.start}:{self.stop} is empty; stop must exceed start")

    @property
    def label(self) -> str:
        """A short human name: the file stem or ``preset-sSEED``, with the split if any."""
        base = Path(self.path).stem if self.path is not None else f"{self.preset}-s{self.seed}"
        if self.start is None and self.stop is None:
            return base
        return f"{base}[{'' if self.start is None else self.start}:{'' if self.stop is None else self.stop}]"

    def to_dict(self) -> dict[str, Any]:
        """The fields that are set (what a TOML table holds)."""
        out: dict[str, Any] = {}
        if self.path is not None:
            out["path"] = self.path
        else:
            out.update(preset=self.preset, seed=int(self.seed))
            if self.frames is not None:
                out["frames"] = int(self.frames)
            if self.images:
                out["images"] = True
            if self.overrides:
                out["overrides"] = list(self.overrides)
            if self.rig_of is not None:
                out["rig_of"] = self.rig_of
        for name in ("start", "stop"):
            if getattr(self, name) is not None:
                out[name] = int(getattr(self, name))
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str) -> RecordingSpec:
        """Build from a TOML table; unknown keys and wrong types raise ValidationError naming ``where``."""
        if not isinstance(data, Mapping):
            raise ValidationError(f"{where}: expected a table with path = FILE or preset = NAME")
        allowed = {
            "path": str,
            "preset": str,
            "seed": int,
            "frames": int,
            "images": bool,
            "overrides": list,
            "start": int,
            "stop": int,
            "rig_of": str,
        }
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            raise ValidationError(f"{where}: unknown key {unknown[0]!r} (keys: {', '.join(allowed)})")
        for key, value in data.items():
            wrong_bool = isinstance(value, bool) and allowed[key] is not bool
            if not isinstance(value, allowed[key]) or wrong_bool:
                raise ValidationError(f"{where}.{key} = {value!r}: expected {allowed[key].__name__}")
        if not all(isinstance(item, str) for item in data.get("overrides", [])):
            raise ValidationError(f'{where}.overrides: expected an array of "key=value" strings')
        try:
            return cls(**{k: tuple(v) if k == "overrides" else v for k, v in data.items()})
        except ValidationError as exc:
            raise ValidationError(f"{where}: {exc}") from None

    def identity(self) -> dict[str, Any]:
        """What determines the recording's content: the file's SHA-256, or the preset, seed and frames."""
        out = self.to_dict()
        if self.preset is not None:
            from handeye_opt.sim.scenario import preset_names

            if self.preset not in preset_names():
                raise ValidationError(f"unknown preset {self.preset!r}; presets: {', '.join(preset_names())}")
        if self.path is not None:
            out = {"sha256": file_digest(self.path), **{k: v for k, v in out.items() if k != "path"}}
        return out

    def load(self) -> Recording:
        """Read or simulate the recording (cached per process), cut to the split."""
        return _load(self)


def simulate(spec: RecordingSpec) -> Recording:
    """Simulate a preset spec with the project's simulator (``handeye_opt.sim.simulate``)."""
    from handeye_opt.sim import calibration_of_scene
    from handeye_opt.sim import simulate as simulate_preset

    if spec.rig_of is not None:
        return calibration_of_scene(
            spec.rig_of, int(spec.seed), spec.preset, spec.frames, images=spec.images, overrides=spec.overrides
        )
    return simulate_preset(spec.preset, spec.frames, int(spec.seed), images=spec.images, overrides=spec.overrides)


@functools.lru_cache(maxsize=4)
def _whole(spec: RecordingSpec) -> Recording:
    return load_recording(spec.path) if spec.path is not None else simulate(spec)


def _load(spec: RecordingSpec) -> Recording:
    rec = _whole(dataclasses.replace(spec, start=None, stop=None))  # the splits of one recording share it
    if spec.start is not None or spec.stop is not None:
        if spec.start is not None and spec.start >= rec.n_frames:
            raise ValidationError(
                f"recording {spec.label}: split starts at {spec.start} but it has {rec.n_frames} frames"
            )
        rec = rec[spec.start : spec.stop]
    return rec


@dataclass(frozen=True)
class Case:
    """A scene to score on, with the recordings some methods need first.

    Parameters
    ----------
    name : str
        Unique within a comparison; names the output folders.
    scene : RecordingSpec
        The recording every method is scored on.
    dataset : str
        The table column group it belongs to (the preset or the file stem by default); cases of one
        dataset (several seeds) are pooled in the paper-layout table.
    calibration : RecordingSpec, optional
        A calibration session of the same rig (board poses); target-based methods calibrate here.
    training : tuple of RecordingSpec
        Recordings learned methods are trained on.
    """

    name: str
    scene: RecordingSpec
    dataset: str = ""
    calibration: RecordingSpec | None = None
    training: tuple[RecordingSpec, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        check_name(self.name, "case name")
        if not self.dataset:
            object.__setattr__(self, "dataset", self.scene.preset or Path(self.scene.path).stem)
        object.__setattr__(self, "training", tuple(self.training))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "dataset": self.dataset, "scene": self.scene.to_dict()}
        if self.calibration is not None:
            out["calibration"] = self.calibration.to_dict()
        if self.training:
            out["training"] = [spec.to_dict() for spec in self.training]
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str) -> Case:
        """Build from a ``[[cases]]`` TOML table; errors name ``where``."""
        if not isinstance(data, Mapping):
            raise ValidationError(f"{where}: expected a table with name and scene")
        unknown = sorted(set(data) - {"name", "dataset", "scene", "calibration", "training"})
        if unknown:
            raise ValidationError(
                f"{where}: unknown key {unknown[0]!r} (keys: name, dataset, scene, calibration, training)"
            )
        if "scene" not in data:
            raise ValidationError(f"{where}: missing [scene] (path = FILE or preset = NAME)")
        scene = RecordingSpec.from_dict(data["scene"], f"{where}.scene")
        calibration = None
        if "calibration" in data:
            calibration = RecordingSpec.from_dict(data["calibration"], f"{where}.calibration")
        training = data.get("training", [])
        if not isinstance(training, list):
            raise ValidationError(f"{where}.training: expected an array of tables ([[cases.training]])")
        name = data.get("name", scene.label)
        dataset = data.get("dataset", "")
        if not isinstance(name, str) or not isinstance(dataset, str):
            raise ValidationError(f"{where}: name and dataset must be strings")
        return cls(
            name=name,
            scene=scene,
            dataset=dataset,
            calibration=calibration,
            training=tuple(RecordingSpec.from_dict(t, f"{where}.training[{i}]") for i, t in enumerate(training)),
        )


def cases_from_files(
    paths: list[str], *, calibration: str | None = None, training: list[str] | None = None
) -> list[Case]:
    """One case per scene file, all sharing an optional calibration session and training recordings."""
    calib = RecordingSpec(path=calibration) if calibration else None
    train = tuple(RecordingSpec(path=p) for p in training or ())
    cases = [
        Case(
            name=safe_name(RecordingSpec(path=p).label), scene=RecordingSpec(path=p), calibration=calib, training=train
        )
        for p in paths
    ]
    return unique_names(cases)


def cases_from_presets(
    presets: list[str],
    seeds: list[int],
    frames: int | None,
    *,
    calibration: str | None = None,
    training: list[str] | None = None,
    images: bool = False,
) -> list[Case]:
    """One case per (preset, seed): the simulated scene of ``frames`` frames (rendered if ``images``).

    Its calibration session is the file ``calibration`` if given, else the ``calibration-rcm``
    session of the same simulated rig and hand-eye (:func:`handeye_opt.sim.calibration_of_scene`).
    """
    calib = RecordingSpec(path=calibration) if calibration else None
    train = tuple(RecordingSpec(path=p) for p in training or ())
    return [
        Case(
            name=f"{preset}-s{seed}",
            scene=RecordingSpec(preset=preset, seed=seed, frames=frames, images=images),
            dataset=preset,
            calibration=calib or RecordingSpec(preset="calibration-rcm", seed=seed, rig_of=preset),
            training=train,
        )
        for preset in presets
        for seed in seeds
    ]


def safe_name(label: str) -> str:
    """``label`` with every character other than letters, digits and ``_.+-`` replaced by ``_``."""
    cleaned = re.sub(r"[^A-Za-z0-9_.+-]", "_", label).lstrip("_.+-")
    return cleaned or "case"


def unique_names(cases: list[Case]) -> list[Case]:
    """Suffix repeated case names with ``-2``, ``-3``, ... so output folders never collide."""
    seen: dict[str, int] = {}
    out = []
    for case in cases:
        count = seen.get(case.name, 0) + 1
        seen[case.name] = count
        if count > 1:
            case = Case(f"{case.name}-{count}", case.scene, case.dataset, case.calibration, case.training)
        out.append(case)
    return out


def check_cases(cases: list[Case]) -> list[Case]:
    """Raise ValidationError if there are no cases or two share a name."""
    if not cases:
        raise ValidationError("no cases: give recordings, --preset NAME, or a --config with [[cases]]")
    names = [c.name for c in cases]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValidationError(f"case name {dup[0]!r} is used twice; case names must be unique")
    return cases


def warn_scored_on_training(cases: Sequence[Case]) -> None:
    """Log a warning for each case whose scene shares frames with one of its training recordings."""
    for case in cases:
        for spec in case.training:
            if _overlap(case.scene, spec):
                logger.warning(
                    "case %s: the scene %s shares frames with the training recording %s, so a learned method is "
                    "scored on frames it was trained on; split them (start/stop) or train on other recordings",
                    case.name, case.scene.label, spec.label,
                )  # fmt: skip


def _overlap(a: RecordingSpec, b: RecordingSpec) -> bool:
    """Whether two specs name the same recording (one file, or one preset run) and their splits share frames."""
    if a.path is not None or b.path is not None:
        same = a.path is not None and b.path is not None and Path(a.path).resolve() == Path(b.path).resolve()
    else:
        same = dataclasses.replace(a, start=None, stop=None) == dataclasses.replace(b, start=None, stop=None)
    end_a, end_b = (math.inf if s.stop is None else s.stop for s in (a, b))
    return same and max(a.start or 0, b.start or 0) < min(end_a, end_b)
