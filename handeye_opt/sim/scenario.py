"""Scenarios: every simulator parameter in nested sections, presets as TOML, overrides, validation.

A :class:`Scenario` is frozen and checked on construction: each section's dataclass validates its
own fields and raises :class:`~handeye_opt.errors.ValidationError` naming ``section.field``. A
scenario comes from a preset (``handeye_opt/sim/presets/<name>.toml``), a TOML file (which may name
a ``preset`` to start from) and ``key.sub=value`` overrides, applied in that order. Values in TOML
and overrides use the sections' units (deg, mm or m as the field name says).
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import ValidationError
from . import checks
from .calibration import CalibrationConfig
from .cameras import CameraConfig
from .detector import DetectorConfig, OccluderConfig
from .kinematic_error import KinematicErrorConfig
from .motion import EcmMotionConfig, HandEyeConfig, InstrumentMotionConfig
from .render import RenderStyle
from .rig import RigConfig

KINDS = ("surgery", "calibration")
"""``surgery``: instruments tracked in the video; ``calibration``: a ChArUco session (:mod:`.calibration`)."""
UNUSED_SETTINGS = {
    "surgery": ("calibration",),
    "calibration": ("frames", "fps", "ecm", "motion", "detector", "occluders", "render"),
}
"""The settings (sections and top-level keys) each kind of scenario does not use."""


@dataclass(frozen=True)
class Scenario:
    """A complete simulator configuration.

    Parameters
    ----------
    name : str
        Recording name.
    kind : {"surgery", "calibration"}
        What is simulated.
    frames : int
        Number of video frames (surgery; a calibration session has ``calibration.n_views``).
    fps : float
        Frame rate, Hz.
    camera, rig, ecm, motion, hand_eye, kinematic_error, detector, occluders, render, calibration
        The sections (see each class).
    """

    name: str = "custom"
    kind: str = "surgery"
    frames: int = 3000
    fps: float = 30.0
    camera: CameraConfig = field(default_factory=CameraConfig)
    rig: RigConfig = field(default_factory=RigConfig)
    ecm: EcmMotionConfig = field(default_factory=EcmMotionConfig)
    motion: InstrumentMotionConfig = field(default_factory=InstrumentMotionConfig)
    hand_eye: HandEyeConfig = field(default_factory=HandEyeConfig)
    kinematic_error: KinematicErrorConfig = field(default_factory=KinematicErrorConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    occluders: OccluderConfig = field(default_factory=OccluderConfig)
    render: RenderStyle = field(default_factory=RenderStyle)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            checks.fail("name", f"{self.name!r} is not a string")
        checks.choice("kind", self.kind, KINDS)
        checks.integer("frames", self.frames, 1)
        checks.number("fps", self.fps, 0.0, 1000.0, strict=True)

    @property
    def duration_s(self) -> float:
        """Length of the surgery sequence, s."""
        return self.frames / self.fps

    # ------------------------------------------------------------------ conversion
    def to_dict(self) -> dict[str, Any]:
        """The scenario as plain data (tuples become lists), suitable for JSON and TOML."""
        return _plain(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "scenario") -> Scenario:
        """Build from nested mappings; unknown sections or keys are an error naming the valid ones."""
        return _build(cls, data, "", source)

    def with_overrides(self, overrides: Iterable[str | tuple[str, Any]], *, source: str = "--set") -> Scenario:
        """A copy with ``key.sub=value`` assignments applied (values parsed as TOML, else taken as text), or
        ``(key.sub, value)`` pairs; errors name ``source``."""
        data = self.to_dict()
        for item in overrides:
            key, value = item if isinstance(item, tuple) else parse_override(item)
            _assign(data, key, value)
        return Scenario.from_dict(data, source=source)

    def ignored_settings(self) -> list[str]:
        """The settings this kind of scenario does not use (:data:`UNUSED_SETTINGS`) whose values differ from
        the defaults: set for nothing (a surgery preset turned into a calibration session, a detector section
        in a calibration file)."""
        mine, default = self.to_dict(), Scenario().to_dict()
        return [name for name in UNUSED_SETTINGS[self.kind] if mine[name] != default[name]]

    def merged(self, data: Mapping[str, Any], *, source: str) -> Scenario:
        """A copy with the values of nested mappings ``data`` (e.g. a TOML file) replacing its own."""
        merged = self.to_dict()
        _merge(merged, data, "", source)
        return Scenario.from_dict(merged, source=source)


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def _build(cls: type, data: Mapping[str, Any], prefix: str, source: str) -> Any:
    if not isinstance(data, Mapping):
        where = prefix.rstrip(".") or "scenario"
        raise ValidationError(f"{source}: {where} must be a table of keys, got {data!r}")
    hints = typing.get_type_hints(cls)
    known = [f.name for f in dataclasses.fields(cls)]
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in known:
            raise ValidationError(
                f"{source}: unknown key {prefix + key!r}; valid keys{' in ' + prefix.rstrip('.') if prefix else ''}: "
                f"{', '.join(known)}"
            )
        kind = hints[key]
        if dataclasses.is_dataclass(kind):
            kwargs[key] = _build(kind, value, f"{prefix}{key}.", source)
        elif typing.get_origin(kind) is tuple and isinstance(value, list):
            kwargs[key] = tuple(value)
        else:
            kwargs[key] = value
    try:
        return cls(**kwargs)
    except ValidationError as exc:  # the section names its field (section.field: ...)
        raise ValidationError(f"{source}: {exc}") from None


def _merge(base: dict[str, Any], data: Mapping[str, Any], prefix: str, source: str) -> None:
    for key, value in data.items():
        if isinstance(value, Mapping):
            if key not in base or not isinstance(base[key], dict):
                valid = ", ".join(k for k, v in base.items() if isinstance(v, dict))
                raise ValidationError(f"{source}: unknown section {prefix + key!r}; sections: {valid}")
            _merge(base[key], value, f"{prefix}{key}.", source)
        else:
            base[key] = value


def parse_override(item: str) -> tuple[str, Any]:
    """Split ``key.sub=value``; the value is read as a TOML value (``2``, ``1.5``, ``true``, ``[1, 2]``,
    ``"text"``), and a bare word that is not TOML is taken as a string."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ValidationError(f"--set {item!r}: expected key=value, e.g. --set detector.sigma_px=2.0")
    try:
        value = tomllib.loads(f"value = {text.strip()}")["value"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    return key, value


def _assign(data: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node = data
    for depth, part in enumerate(parts[:-1]):
        child = node.get(part)
        if not isinstance(child, dict):
            sections = ", ".join(k for k, v in node.items() if isinstance(v, dict))
            where = ".".join(parts[:depth])
            raise ValidationError(
                f"--set {key}: unknown section {'.'.join(parts[: depth + 1])!r}; "
                f"sections{' of ' + where if where else ''}: {sections}"
            )
        node = child
    last = parts[-1]
    if last not in node:
        where = ".".join(parts[:-1])
        raise ValidationError(
            f"--set {key}: unknown key {key!r}; valid keys{' in ' + where if where else ''}: {', '.join(node)}"
        )
    if isinstance(node[last], dict):
        raise ValidationError(f"--set {key}: {key!r} is a section; set one of its keys: {', '.join(node[last])}")
    node[last] = value


# ---------------------------------------------------------------------- presets and files


DEFAULT_PRESET = "glove-suturing"
"""The preset a simulation starts from when neither the caller nor the scenario file names one."""


def preset_names() -> tuple[str, ...]:
    """Names of the packaged presets."""
    folder = resources.files("handeye_opt.sim").joinpath("presets")
    return tuple(sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml")))


def load_preset(name: str) -> Scenario:
    """The packaged preset ``name`` (see :func:`preset_names`); a preset that names another
    (``preset = "..."``) is that one's values with its own over them."""
    names = preset_names()
    if name not in names:
        raise ValidationError(f"unknown preset {name!r}; presets: {', '.join(names)}")
    text = resources.files("handeye_opt.sim").joinpath("presets").joinpath(f"{name}.toml").read_text()
    data = tomllib.loads(text)
    base = data.pop("preset", None)
    return (load_preset(base) if base not in (None, name) else Scenario()).merged(data, source=f"preset {name}")


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ValidationError(f"{path}: no such scenario file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValidationError(f"{path}: cannot read the scenario file ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValidationError(f"{path}: not valid TOML ({exc})") from None


def load_scenario_file(path: str | Path, base: Scenario | None = None) -> Scenario:
    """A scenario TOML file's values over ``base``, else over the preset it names (``preset = "..."``),
    else over the defaults."""
    data = _read_toml(Path(path))
    preset = data.pop("preset", None)
    if base is None:
        base = load_preset(preset) if preset is not None else Scenario()
    return base.merged(data, source=str(path))


def scenario_file_preset(path: str | Path) -> str | None:
    """The preset a scenario TOML file names (``preset = "..."``), if any."""
    preset = _read_toml(Path(path)).get("preset")
    if preset is not None and not isinstance(preset, str):
        raise ValidationError(f"{path}: preset = {preset!r}, expected a preset name ({', '.join(preset_names())})")
    return preset


def resolve_scenario(
    scenario: Scenario | str | None = None,
    *,
    file: str | Path | None = None,
    overrides: Iterable[str] | Mapping[str, Any] | None = (),
    frames: int | None = None,
) -> Scenario:
    """The scenario a run uses: a preset name or Scenario, then a file's values, overrides (``key.sub=value``
    strings, or a mapping of ``key.sub`` to values), and ``frames``."""
    if isinstance(scenario, str):
        base: Scenario | None = load_preset(scenario)
    elif scenario is None or isinstance(scenario, Scenario):
        base = scenario
    else:
        raise ValidationError(f"scenario: {type(scenario).__name__}, expected a Scenario or a preset name")
    if file is not None:
        base = load_scenario_file(file, base)
    if overrides is None:
        overrides = []
    elif isinstance(overrides, str):
        overrides = [overrides]
    elif isinstance(overrides, Mapping):
        overrides = [(str(key), value) for key, value in overrides.items()]
    overrides = list(overrides)
    base = base if base is not None else Scenario()
    if overrides:
        base = base.with_overrides(overrides)
    return base.with_overrides([("frames", frames)], source="the frames argument") if frames is not None else base
