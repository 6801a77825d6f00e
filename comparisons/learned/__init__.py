"""The learned comparison mode: the seed paper's LSTM (``lstm``) and its predecessor's (``lstm-fixed``).

The names below are imported on first use (:mod:`handeye_opt._lazy`), so that the registry's entry
points (:mod:`.methods`) list the methods without loading torch.
"""

from typing import TYPE_CHECKING

from handeye_opt._lazy import lazy_exports

_EXPORTS = {
    "CheckpointError": ".checkpoint",
    "load_model": ".checkpoint",
    "save_model": ".checkpoint",
    "TrainConfig": ".config",
    "LstmFixedMethod": ".methods",
    "LstmMethod": ".methods",
    "TrainedModel": ".train",
    "train": ".train",
}
__all__ = [
    "CheckpointError",
    "LstmFixedMethod",
    "LstmMethod",
    "TrainConfig",
    "TrainedModel",
    "load_model",
    "save_model",
    "train",
]
__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)

if TYPE_CHECKING:
    from .checkpoint import CheckpointError, load_model, save_model
    from .config import TrainConfig
    from .methods import LstmFixedMethod, LstmMethod
    from .train import TrainedModel, train
