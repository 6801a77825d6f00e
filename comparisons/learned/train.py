"""Training the learned hand-eye methods: Adam on the paper's loss, seeded, with validation and a loss-curve figure."""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import time
from collections.abc import Iterator, Sequence

import numpy as np
import torch
from tqdm import tqdm

from handeye_opt.errors import DegenerateMotionError, ParameterError, SolverError, ValidationError
from handeye_opt.recording import Recording

from .checkpoint import TrainedModel, camera_signature
from .config import TrainConfig
from .data import (
    SequenceData,
    batch,
    check_recording,
    check_trainable,
    detections_in_front,
    normalisation,
    prepare,
    windows,
)
from .geometry_torch import inverse, transform_points
from .inference import predict_sequence, reprojection_px
from .loss import loss_terms
from .network import HandEyeNetwork
from .resume import TrainingState, data_digest, load_state, save_state

__all__ = ["TrainedModel", "train", "validation_px"]

log = logging.getLogger(__name__)


@contextlib.contextmanager
def torch_settings(threads: int) -> Iterator[None]:
    """Deterministic algorithms and a fixed CPU thread count for the block; the previous settings after it."""
    threads_before = torch.get_num_threads()
    deterministic_before = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(deterministic_before)
        torch.set_num_threads(threads_before)


def validation_px(model: TrainedModel, sequences: Sequence[SequenceData], T_cam_ecm: np.ndarray | None = None) -> float:
    """Mean reprojection error (px) over the detections of ``sequences``: the model's online outputs.

    With ``T_cam_ecm (4, 4)`` the error of that fixed hand-eye instead (the nominal one, for reference).
    """
    errors = []
    for seq in sequences:
        T = predict_sequence(model, seq) if T_cam_ecm is None else np.broadcast_to(T_cam_ecm, (seq.n_frames, 4, 4))
        errors.append(reprojection_px(np.ascontiguousarray(T), seq))
    values = np.concatenate(errors) if errors else np.zeros(0)
    return float(values.mean()) if values.size else float("nan")


def _step_inputs(network: HandEyeNetwork, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """The hand-eye per frame and the (corrected) PSM poses for a batch."""
    T_ecm_cam, _ = network(b["images"], b["kinematics"])
    T_ecm_psm = b["T_ecm_psm"]
    if network.robot is not None:
        tips_ecm = transform_points(T_ecm_psm[:, :, b["keypoint_psm"]], b["offsets"][:, None])
        detections = (2.0 * b["pixels"] / b["camera_size"][:, None, None] - 1.0) * b["weights"][..., None]
        T_ecm_psm = network.correct_kinematics(inverse(T_ecm_cam), b["kinematics"], T_ecm_psm, tips_ecm, detections)
    return T_ecm_cam, T_ecm_psm


def _train_epoch(
    network: HandEyeNetwork,
    optimiser: torch.optim.Optimizer,
    sequences: Sequence[SequenceData],
    order: np.ndarray,
    config: TrainConfig,
    bar: tqdm,
    epoch: int,
    val_px: float,
) -> dict[str, float]:
    """Epoch ``epoch`` (from 1): a pass over the windows ``order`` (rows of :func:`windows`); the summed loss terms.

    ``val_px`` (the validation error after the previous epoch) is shown on the bar.
    """
    network.train()
    sums = dict.fromkeys(("loss", "z", "proj", "diff"), 0.0)
    for first in range(0, len(order), config.batch_size):
        b = batch(sequences, order[first : first + config.batch_size], config.sequence_length)
        terms = loss_terms(*_step_inputs(network, b), b, config)
        if not torch.isfinite(terms["loss"]):
            raise _diverged(f"in epoch {epoch} (loss {float(terms['loss'].detach())})", config)
        optimiser.zero_grad(set_to_none=True)
        terms["loss"].backward()
        optimiser.step()
        values = {key: float(terms[key].detach()) for key in sums}
        for key, value in values.items():
            sums[key] += value
        bar.set_postfix_str(
            f"epoch {epoch} (validation after {epoch - 1}: {val_px:.1f} px); loss {values['loss']:.2f}, "
            f"L_z {values['z']:.4f}, L_proj {values['proj']:.1f}, L_diff {values['diff']:.2f}",
            refresh=False,
        )
        bar.update()
    return sums


def _diverged(where: str, config: TrainConfig) -> SolverError:
    return SolverError(
        f"training diverged {where}; no model was written: lower the learning rates (lr_handeye "
        f"{config.lr_handeye:g}, lr_robot {config.lr_robot:g})"
    )


def _check_inputs(
    config: TrainConfig, train_recordings: Sequence[Recording], val_recordings: Sequence[Recording]
) -> None:
    """Refuse, before any frame is read, recordings that lack a stream, give nothing to train or validate
    on, or whose detections all lie behind the camera under the nominal hand-eye."""
    for role, recordings in (("training", train_recordings), ("validation", val_recordings)):
        for index, rec in enumerate(recordings):
            check_recording(rec, config)
            try:
                check_trainable(rec, config, role)
            except (DegenerateMotionError, ValidationError) as exc:
                raise type(exc)(f"{role} recording {index + 1} ({rec.name!r}): {exc}") from None
        if recordings and not sum(detections_in_front(rec, config) for rec in recordings):
            raise DegenerateMotionError(
                f"no {role} detection lies in front of the camera (min_depth_m={config.min_depth_m:g} m or more) "
                "under the nominal hand-eye, so no reprojection term would contribute: check the convention of "
                "nominal_T_cam_ecm (ECM to the OpenCV camera frame, z forward; default the dVRK's ISI flip "
                "diag(-1, -1, 1, 1)) and that min_depth_m is in metres"
            )


def _cameras(recordings: Sequence[Recording]) -> list[list[float]]:
    """The distinct cameras of ``recordings`` (:func:`~comparisons.learned.checkpoint.camera_signature` each)."""
    out: list[list[float]] = []
    for rec in recordings:
        entry = camera_signature(rec.camera)
        if entry not in out:
            out.append(entry)
    return out


def train(
    config: TrainConfig,
    train_recordings: Sequence[Recording],
    val_recordings: Sequence[Recording] = (),
    progress: bool = True,
    *,
    state: str | os.PathLike | None = None,
    resume: bool = False,
) -> TrainedModel:
    """Train the ``config.method`` network on ``train_recordings`` (all together), validating each epoch.

    Parameters
    ----------
    config : TrainConfig
    train_recordings, val_recordings : sequence of Recording
        Each needs kinematics for ``config.psms``, the keypoints ``config.keypoints`` and images.
    progress : bool
        Show a tqdm bar on stderr with the running loss terms and the validation error.
    state : path, optional
        Write the training state there after every epoch (:mod:`~comparisons.learned.resume`).
    resume : bool
        Continue from ``state`` (made with the same settings, ``epochs`` aside, and recordings) up to
        ``config.epochs``; the weights are those of an uninterrupted training.

    Raises
    ------
    DegenerateMotionError
        When a training or validation recording holds fewer than :data:`~comparisons.learned.data.MIN_DETECTIONS`
        detections, or none of a role's lies in front of the camera under ``nominal_T_cam_ecm``.
    ValidationError
        When a training recording is shorter than ``sequence_length``.
    SolverError
        When the loss or the network's outputs stop being finite (the training diverged).

    Returns
    -------
    TrainedModel
        The network (in eval mode) and ``history``: per-epoch ``loss``, ``z`` (rad), ``proj`` (px),
        ``diff`` (px), ``val_px`` (mean validation reprojection error), ``lr_handeye``; and
        ``val_px_nominal`` (the nominal hand-eye's validation error), ``train_s``, ``windows``.

    Notes
    -----
    Adam with two parameter groups (hand-eye network at ``lr_handeye``, robot calibration network at
    ``lr_robot``), both multiplied by ``lr_decay`` every ``lr_decay_every`` epochs. The same
    configuration, data and thread count give the same weights.
    """
    start = time.perf_counter()
    if resume and state is None:
        raise ParameterError("resume needs the state file to continue from (state=...)")
    _check_inputs(config, train_recordings, val_recordings)
    with torch_settings(config.threads):
        train_seqs = [prepare(rec, config, progress) for rec in train_recordings]
        val_seqs = [prepare(rec, config, progress) for rec in val_recordings]
        rows = windows(train_seqs, config.sequence_length, config.stride)
        torch.manual_seed(config.seed)
        network = HandEyeNetwork(config, normalisation(train_seqs))
        groups = [{"params": network.handeye_parameters(), "lr": config.lr_handeye}]
        if network.robot is not None:
            groups.append({"params": network.robot_parameters(), "lr": config.lr_robot})
        optimiser = torch.optim.Adam(groups)
        schedule = torch.optim.lr_scheduler.StepLR(optimiser, step_size=config.lr_decay_every, gamma=config.lr_decay)
        model = TrainedModel(network, cameras=_cameras(train_recordings))
        generator = torch.Generator().manual_seed(config.seed)
        digest = data_digest([*train_seqs, *val_seqs]) if state is not None else ""
        history: dict
        if resume:
            saved = load_state(state, config, digest)  # type: ignore[arg-type]
            network.load_state_dict(saved.network)
            optimiser.load_state_dict(saved.optimiser)
            schedule.load_state_dict(saved.schedule)
            generator.set_state(saved.generator)
            history, first_epoch, earlier_s = saved.history, saved.epochs_done, saved.train_s
        else:
            nominal = np.asarray(config.nominal_T_cam_ecm, dtype=np.float64).reshape(4, 4)
            history = {key: [] for key in ("loss", "z", "proj", "diff", "val_px", "lr_handeye")}
            history["val_px_nominal"] = validation_px(model, val_seqs, nominal)
            history["windows"] = int(len(rows))
            first_epoch, earlier_s = 0, 0.0
        n_batches = math.ceil(len(rows) / config.batch_size)
        bar = tqdm(
            total=max(config.epochs - first_epoch, 0) * n_batches,
            desc=f"train {config.method}",
            unit="step",
            disable=not progress,
            file=sys.stderr,
            dynamic_ncols=True,
        )
        val_px = history["val_px"][-1] if history["val_px"] else history["val_px_nominal"]
        try:
            for epoch in range(first_epoch, config.epochs):
                order = rows[torch.randperm(len(rows), generator=generator).numpy()]
                sums = _train_epoch(network, optimiser, train_seqs, order, config, bar, epoch + 1, val_px)
                history["lr_handeye"].append(float(optimiser.param_groups[0]["lr"]))
                schedule.step()
                network.eval()
                val_px = validation_px(model, val_seqs)
                if val_seqs and not np.isfinite(val_px):  # without validation recordings it is NaN
                    raise _diverged(
                        f"in epoch {epoch + 1} (no validation detection projects in front of the camera under "
                        "the network's hand-eye, or its outputs are not finite)",
                        config,
                    )
                for key, total in sums.items():
                    history[key].append(total / n_batches)
                history["val_px"].append(val_px)
                log.info(
                    "epoch %d/%d: loss %.3f, L_proj %.2f px, validation %.2f px",
                    epoch + 1,
                    config.epochs,
                    history["loss"][-1],
                    history["proj"][-1],
                    val_px,
                )
                if state is not None:
                    snapshot = TrainingState(
                        epoch + 1, network.state_dict(), optimiser.state_dict(), schedule.state_dict(),
                        generator.get_state(), history, earlier_s + time.perf_counter() - start,
                    )  # fmt: skip
                    save_state(state, snapshot, config, digest)
        finally:
            bar.close()
    network.eval()
    history["train_s"] = earlier_s + time.perf_counter() - start
    model.history = history
    return model
