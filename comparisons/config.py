"""The comparison file: a TOML document that fully reproduces a compare run (cases, methods, parameters).

Example::

    schema_version = 1
    methods = ["pnp", "gtsam-window"]      # omit for every registered method
    min_confidence = 0.5

    [variants]                               # a method again under another name, with its own parameters
    gtsam-w10 = "gtsam-window"

    [params.gtsam-window]
    window = 30

    [params.gtsam-w10]
    window = 10

    [training.lstm]                          # learned methods' training settings
    epochs = 10

    [[cases]]
    name = "glove-suturing-s0"
    dataset = "glove-suturing"
    scene = { preset = "glove-suturing", seed = 0, frames = 600 }
    calibration = { path = "calib.h5" }
    training = [{ preset = "glove-suturing", seed = 0, frames = 2000, stop = 1500 }]

    [run]                                    # how to run; never changes results
    workers = 2
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from handeye_opt.atomic import atomic_write
from handeye_opt.errors import HandEyeError, ParameterError, ValidationError
from handeye_opt.methods import file_path, get_method

from .cases import Case, check_cases, check_name

SCHEMA_VERSION = 1
CONFIG_NAME = "compare.toml"


@dataclass(frozen=True)
class CompareConfig:
    """Everything a compare run depends on.

    Parameters
    ----------
    cases : tuple of Case
    methods : tuple of str, optional
        Method names; ``None`` runs every registered method (those that cannot run show as n/a).
    params : dict
        Per-method parameter overrides, ``{method: {key: value}}``.
    variants : dict
        Extra method names, each running a registered method under its own parameters, ``{label: method}``
        (an ablation: ``{"gtsam-w10": "gtsam-window"}`` with ``params["gtsam-w10"] = {"window": 10}``).
    training : dict
        Per learned method training settings (``comparisons.learned.TrainConfig`` fields), ``{method: {key: value}}``.
    min_confidence : float
        Scoring threshold on detector confidence.
    figures : bool
        Whether to draw the figures.
    paper : bool
        Print the table beside the seed paper's published figures.
    workers : int
        Local processes (execution only).
    dask : str, optional
        Dask scheduler address, or ``"local"`` for a local cluster (execution only).
    """

    cases: tuple[Case, ...]
    methods: tuple[str, ...] | None = None
    params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    training: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    variants: Mapping[str, str] = field(default_factory=dict)
    min_confidence: float = 0.5
    figures: bool = True
    paper: bool = False
    workers: int = 1
    dask: str | None = None

    def __post_init__(self) -> None:
        if not (0.0 <= float(self.min_confidence) <= 1.0):
            raise ValidationError(f"min_confidence = {self.min_confidence}: must lie in [0, 1]")
        if int(self.workers) < 1:
            raise ValidationError(f"workers = {self.workers}: must be >= 1")
        for label in self.variants:
            check_name(label, "variant name")
        object.__setattr__(self, "cases", tuple(check_cases(list(self.cases))))
        if self.methods is not None:
            object.__setattr__(self, "methods", tuple(self.methods))

    def with_run(self, *, workers: int | None = None, dask: str | None = None) -> CompareConfig:
        """The same comparison run differently (execution settings only)."""
        return replace(self, workers=self.workers if workers is None else workers, dask=dask or self.dask)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"schema_version": SCHEMA_VERSION}
        if self.methods is not None:
            out["methods"] = list(self.methods)
        out.update(min_confidence=float(self.min_confidence), figures=self.figures, paper=self.paper)
        if self.params:
            out["params"] = {m: dict(p) for m, p in self.params.items()}
        if self.training:
            out["training"] = {m: dict(p) for m, p in self.training.items()}
        if self.variants:
            out["variants"] = dict(self.variants)
        out["cases"] = [case.to_dict() for case in self.cases]
        run: dict[str, Any] = {"workers": int(self.workers)}
        if self.dask:
            run["dask"] = self.dask
        out["run"] = run
        return out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise ValidationError(f"cannot write {value!r} ({type(value).__name__}) to a comparison file")


def _toml_key(key: str) -> str:
    bare = key.replace("-", "").replace("_", "").isalnum()
    return key if bare else json.dumps(key)


def to_toml(config: CompareConfig) -> str:
    """The comparison file's text; :func:`from_toml` reads it back to an equal config."""
    data = config.to_dict()
    lines = [f"# handeye-opt compare configuration (re-run with: handeye-opt compare --config {CONFIG_NAME} --out DIR)"]
    for key in ("schema_version", "methods", "min_confidence", "figures", "paper"):
        if key in data:
            lines.append(f"{key} = {_toml_value(data[key])}")
    if data.get("variants"):
        lines += ["", "[variants]"] + [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in data["variants"].items()]
    for section in ("params", "training"):
        for method, values in data.get(section, {}).items():
            lines += ["", f"[{section}.{_toml_key(method)}]"]
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in values.items()]
    for case in data["cases"]:
        lines += ["", "[[cases]]"]
        lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in case.items()]
    lines += ["", "[run]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in data["run"].items()]
    return "\n".join(lines) + "\n"


def from_dict(data: Mapping[str, Any], where: str = "comparison file") -> CompareConfig:
    """Build a config from parsed TOML; every bad key or value raises ValidationError naming it."""
    allowed = {
        "schema_version",
        "methods",
        "min_confidence",
        "figures",
        "paper",
        "params",
        "training",
        "variants",
        "cases",
        "run",
    }
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ValidationError(f"{where}: unknown key {unknown[0]!r} (keys: {', '.join(sorted(allowed))})")
    version = data.get("schema_version", SCHEMA_VERSION)
    if version != SCHEMA_VERSION:
        raise ValidationError(f"{where}: schema_version {version!r} is not supported (this reads {SCHEMA_VERSION})")
    methods = data.get("methods")
    if methods is not None and (not isinstance(methods, list) or not all(isinstance(m, str) for m in methods)):
        raise ValidationError(f"{where}: methods must be an array of method names")
    params, training = data.get("params", {}), data.get("training", {})
    for section, values in (("params", params), ("training", training)):
        if not isinstance(values, Mapping) or not all(isinstance(p, Mapping) for p in values.values()):
            raise ValidationError(f"{where}: [{section}.METHOD] tables hold key = value pairs")
    variants = data.get("variants", {})
    if not isinstance(variants, Mapping) or not all(isinstance(v, str) for v in variants.values()):
        raise ValidationError(f'{where}: [variants] holds LABEL = "METHOD" pairs')
    cases = data.get("cases", [])
    if not isinstance(cases, list):
        raise ValidationError(f"{where}: cases must be an array of tables ([[cases]])")
    run = data.get("run", {})
    if not isinstance(run, Mapping) or set(run) - {"workers", "dask"}:
        raise ValidationError(f"{where}: [run] holds workers = N and dask = ADDRESS only")
    for key, kind in (("min_confidence", (int, float)), ("figures", bool), ("paper", bool)):
        if key in data and (not isinstance(data[key], kind) or (kind is not bool and isinstance(data[key], bool))):
            raise ValidationError(f"{where}: {key} = {data[key]!r} has the wrong type")
    if not isinstance(run.get("workers", 1), int) or not isinstance(run.get("dask", ""), str):
        raise ValidationError(f"{where}: [run] workers must be an integer and dask a string")
    return CompareConfig(
        cases=tuple(Case.from_dict(c, f"{where}: cases[{i}]") for i, c in enumerate(cases)),
        methods=None if methods is None else tuple(methods),
        params={m: dict(p) for m, p in params.items()},
        training={m: dict(p) for m, p in training.items()},
        variants=dict(variants),
        min_confidence=float(data.get("min_confidence", 0.5)),
        figures=bool(data.get("figures", True)),
        paper=bool(data.get("paper", False)),
        workers=int(run.get("workers", 1)),
        dask=run.get("dask") or None,
    )


def from_toml(text: str, where: str = "comparison file") -> CompareConfig:
    """Parse a comparison file's text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValidationError(f"{where}: not valid TOML ({exc})") from None
    return from_dict(data, where)


def load_config(path: str | os.PathLike) -> CompareConfig:
    """Read a comparison file; relative recording and model paths are taken relative to the file's folder."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValidationError(f"comparison file {str(p)!r}: cannot be read ({exc.strerror})") from None
    config = from_toml(text, str(p))
    return _rebase(config, p.resolve().parent)


def _rebase(config: CompareConfig, folder: Path) -> CompareConfig:
    """Relative recording paths, and relative file parameters (a learned method's model), under ``folder``."""

    def fix(spec):
        if spec is None or spec.path is None or Path(spec.path).is_absolute():
            return spec
        return replace(spec, path=str(folder / spec.path))

    cases = tuple(
        replace(c, scene=fix(c.scene), calibration=fix(c.calibration), training=tuple(fix(t) for t in c.training))
        for c in config.cases
    )
    params = {
        label: {
            key: str(folder / value)
            if isinstance(value, str) and value and _is_file_param(config, label, key) and not Path(value).is_absolute()
            else value
            for key, value in values.items()
        }
        for label, values in config.params.items()
    }
    return replace(config, cases=cases, params=params)


def _is_file_param(config: CompareConfig, label: str, key: str) -> bool:
    """Whether parameter ``key`` of method (or variant) ``label`` names a file; unknown ones are not."""
    try:
        param = get_method(config.variants.get(label, label)).params.get(key)
    except HandEyeError:  # an unknown method is reported when the comparison is planned
        return False
    return param is not None and param.type is file_path


def _absolute(config: CompareConfig) -> CompareConfig:
    return _rebase(config, Path.cwd())


def save_config(config: CompareConfig, path: str | os.PathLike) -> Path:
    """Write the comparison file atomically (recording and model paths made absolute so it runs from anywhere)."""
    target = Path(path)
    with atomic_write(target, suffix=".toml") as tmp:
        tmp.write_text(to_toml(_absolute(config)), encoding="utf-8")
    return target


def parse_variants(pairs: list[str]) -> dict[str, str]:
    """``["gtsam-w10=gtsam-window"]`` to ``{"gtsam-w10": "gtsam-window"}``."""
    out: dict[str, str] = {}
    for pair in pairs:
        label, sep, method = (part.strip() for part in pair.partition("="))
        if not sep or not label or not method:
            raise ParameterError(f"--variant {pair!r}: expected LABEL=METHOD, e.g. --variant gtsam-w10=gtsam-window")
        out[label] = method
    return out


def parse_param_overrides(pairs: list[str], option: str = "--param") -> dict[str, dict[str, str]]:
    """``["pnp.sigma_px=2.5"]`` to ``{"pnp": {"sigma_px": "2.5"}}`` (values parsed later by each method);
    ``option`` (``--param`` or ``--train-set``) is what errors name."""
    example = "lstm.epochs=10" if option == "--train-set" else "pnp.sigma_px=2.5"
    out: dict[str, dict[str, str]] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        method, dot, name = key.strip().partition(".")
        if not sep or not dot or not method or not name:
            raise ParameterError(f"{option} {pair!r}: expected METHOD.KEY=VALUE, e.g. {option} {example}")
        out.setdefault(method, {})[name.strip()] = value.strip()
    return out
