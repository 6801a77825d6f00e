"""The comparison harness: every method on the same recordings, one scorer, tables, figures, benchmarks.

The names below are imported on first use (:mod:`handeye_opt._lazy`): the harness loads matplotlib and
every method, which a module of the package that needs neither (the learned methods' registry entry)
should not pay for.
"""

from typing import TYPE_CHECKING

from handeye_opt._lazy import lazy_exports

_EXPORTS = {
    "CompareResult": ".api",
    "compare": ".api",
    "tabulate": ".api",
    "bench": ".bench",
    "Case": ".cases",
    "RecordingSpec": ".cases",
    "cases_from_files": ".cases",
    "cases_from_presets": ".cases",
    "CompareConfig": ".config",
    "from_toml": ".config",
    "load_config": ".config",
    "save_config": ".config",
    "to_toml": ".config",
}
__all__ = [
    "Case",
    "CompareConfig",
    "CompareResult",
    "RecordingSpec",
    "bench",
    "cases_from_files",
    "cases_from_presets",
    "compare",
    "from_toml",
    "load_config",
    "save_config",
    "tabulate",
    "to_toml",
]
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)

if TYPE_CHECKING:
    from .api import CompareResult, compare, tabulate
    from .bench import bench
    from .cases import Case, RecordingSpec, cases_from_files, cases_from_presets
    from .config import CompareConfig, from_toml, load_config, save_config, to_toml
