"""The learned methods as registry entries: ``lstm`` (the seed paper) and ``lstm-fixed`` (its predecessor).

Listing the methods (``handeye-opt methods``, the registry) imports this module only: the network, torch
with it, is imported when a session opens (:mod:`.session`), ~2 s that a listing does not need.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

from handeye_opt.errors import ParameterError
from handeye_opt.methods.base import OnlineMethod, Param, StreamSpec, file_path
from handeye_opt.recording import Recording

if TYPE_CHECKING:
    from .session import LearnedSession


class LstmMethod(OnlineMethod):
    """The seed paper's LSTM: a per-frame hand-eye from images and kinematics (needs a trained model)."""

    name: ClassVar[str] = "lstm"
    family: ClassVar[str] = "learned"
    summary: ClassVar[str] = "seed paper's LSTM (images + kinematics -> per-frame hand-eye); needs a trained model"
    requires: ClassVar[tuple[str, ...]] = ("kinematics", "keypoints", "images")
    needs_training: ClassVar[bool] = True
    params: ClassVar[dict[str, Param]] = {
        "model": Param(None, "trained model file (.pt) from `handeye-opt train`", type=file_path),
    }

    def _model_path(self, params: dict[str, Any]) -> str:
        path = params.get("model")
        if not path:
            raise ParameterError(
                f"method {self.name} needs a trained model: pass --param model=MODEL.pt "
                f"(train one with `handeye-opt train --method {self.name} --train REC.h5 ... -o MODEL.pt`)"
            )
        return str(path)

    def check(self, recording: Recording, params: dict[str, Any]) -> None:
        self._model_path(params)
        super().check(recording, params)

    def session(self, spec: StreamSpec, params: dict[str, Any]) -> LearnedSession:
        from .checkpoint import load_model
        from .session import LearnedSession

        return LearnedSession(load_model(self._model_path(params), method=self.name), spec, self.name)


class LstmFixedMethod(LstmMethod):
    """The predecessor's LSTM: the same network trained assuming one hand-eye per sequence (no ``L_diff``)."""

    name: ClassVar[str] = "lstm-fixed"
    summary: ClassVar[str] = "predecessor LSTM trained with a constant hand-eye per sequence; needs a trained model"
