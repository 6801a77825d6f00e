"""What ``handeye-opt train`` does: check the outputs and recordings, train, write the model and its loss curves.

Imported when the command runs (:mod:`.cli` registers it): it loads torch and matplotlib.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from handeye_opt.atomic import check_writable
from handeye_opt.errors import DegenerateMotionError, MissingStreamError, ParameterError, ValidationError
from handeye_opt.recording import Recording
from handeye_opt.recording_io import load_recording

from .config import TrainConfig, parse_settings
from .data import MIN_DETECTIONS, check_recording, check_trainable, detection_count, split_recordings
from .figures import FIGURE_SUFFIXES, save_loss_curve
from .resume import state_path
from .train import train


def _checked(path: str, config: TrainConfig) -> Recording:
    """The recording at ``path``, checked for what ``config`` trains on; errors name the file."""
    recording = load_recording(path)
    try:
        check_recording(recording, config)
    except (MissingStreamError, ValidationError) as exc:
        raise type(exc)(f"{path}: {exc}") from None
    return recording


def _held_out(
    paths: list[str], recordings: list[Recording], config: TrainConfig
) -> tuple[list[Recording], list[Recording]]:
    """Without --val: the last ``val_fraction`` of each training recording validates; errors name the file and split."""
    split = f"holding out the last {config.val_fraction:.0%} of each training recording for validation (no --val given)"
    fix = "pass --val REC, or change the split with --set val_fraction=F"
    train_recs, val_recs = [], []
    for path, recording in zip(paths, recordings, strict=True):
        try:
            (train_part,), (val_part,) = split_recordings([recording], config.val_fraction)
        except ValidationError:
            raise ValidationError(f"{path}: {recording.n_frames} frames, too few for {split}; {fix}") from None
        detections = detection_count(val_part, config)
        if detections < MIN_DETECTIONS:
            raise DegenerateMotionError(
                f"{path}: {split} leaves {detections} detected keypoints to validate on, fewer than "
                f"{MIN_DETECTIONS}; {fix}"
            )
        if train_part.n_frames < config.sequence_length:
            raise ValidationError(
                f"{path}: {split} leaves {train_part.n_frames} frames to train on, fewer than sequence_length="
                f"{config.sequence_length}; {fix}, or --set sequence_length=N"
            )
        train_recs.append(train_part)
        val_recs.append(val_part)
    return train_recs, val_recs


def _require_trainable(paths: list[str], recordings: list[Recording], config: TrainConfig, role: str) -> None:
    """Refuse, naming the file, a ``role`` recording that gives nothing to train or validate on (no frame is read)."""
    for path, recording in zip(paths, recordings, strict=True):
        try:
            check_trainable(recording, config, role)
        except (DegenerateMotionError, ValidationError) as exc:
            raise type(exc)(f"{path}: {exc}") from None


def _loss_stem(output: Path) -> str:
    """The loss figures' path without suffix: ``MODEL.pt`` -> ``MODEL-loss`` (``.png``, ``.pdf``)."""
    return output.with_suffix("").as_posix() + "-loss"


def _check_state(state: Path, resume: bool) -> None:
    """Before any frame is read: ``--resume`` needs ``state``; without it an existing state is replaced (said)."""
    if resume and not state.is_file():
        raise ParameterError(
            f"--resume: {state}: no training state to resume (it is written after each epoch); train without --resume"
        )
    if not resume and state.is_file():
        print(f"replacing the training state {state} of an earlier training (--resume continues it)", file=sys.stderr)


def _warn_validating_on_training(train_paths: list[str], val_paths: list[str]) -> None:
    """Say when a validation recording is also a training one: its error then measures the fit, not the model."""
    training = {Path(p).resolve() for p in train_paths}
    both = [p for p in val_paths if Path(p).resolve() in training]
    if both:
        print(
            f"warning: {', '.join(both)} is both trained and validated on: the validation error measures the fit "
            "to the training frames; give other recordings with --val, or none (the last part of each is held out)",
            file=sys.stderr,
        )


def run_train(args: argparse.Namespace) -> int:
    overrides: dict[str, object] = dict(parse_settings(args.set))
    for name in ("epochs", "seed"):
        value = getattr(args, name)
        if value is not None and name in overrides:  # one of them was dropped without a word
            raise ParameterError(f"--{name} {value} and --set {name}={overrides[name]}: give {name} once")
        if value is not None:
            overrides[name] = value
    config = TrainConfig(method=args.method).with_overrides(overrides)
    output, state = Path(args.output), state_path(args.output)
    figures = _loss_stem(output)
    for path in (output, state, *(figures + suffix for suffix in FIGURE_SUFFIXES)):
        check_writable(path, inputs=[*args.train, *args.val])  # before the training, not after it
    _check_state(state, args.resume)
    _warn_validating_on_training(args.train, args.val)
    train_recs = [_checked(path, config) for path in args.train]
    val_recs = [_checked(path, config) for path in args.val]
    val_paths = args.val
    if not val_recs:
        train_recs, val_recs = _held_out(args.train, train_recs, config)
        val_paths = args.train
        print(f"validating on the last {config.val_fraction:.0%} of each training recording (no --val given)")
    _require_trainable(args.train, train_recs, config, "training")
    _require_trainable(val_paths, val_recs, config, "validation")
    try:
        model = train(config, train_recs, val_recs, progress=not args.no_progress, state=state, resume=args.resume)
    except KeyboardInterrupt:
        if state.is_file():
            print(f"interrupted; {state} holds the last finished epoch: continue with --resume", file=sys.stderr)
        raise
    model.save(output)
    state.unlink(missing_ok=True)
    png, pdf = save_loss_curve(model, figures)
    h = model.history
    print(
        f"{config.method}: {config.epochs} epochs on {sum(r.n_frames for r in train_recs)} frames "
        f"({h['windows']} windows) in {h['train_s']:.1f} s"
    )
    print(
        f"final loss {h['loss'][-1]:.3f} (L_z {h['z'][-1]:.4f} rad, L_proj {h['proj'][-1]:.2f} px, "
        f"L_diff {h['diff'][-1]:.2f} px)"
    )
    print(
        f"validation reprojection {h['val_px'][-1]:.2f} px (nominal hand-eye {h['val_px_nominal']:.2f} px, "
        f"best {min(h['val_px']):.2f} px at epoch {1 + h['val_px'].index(min(h['val_px']))})"
    )
    print(f"wrote {output}; loss curves {png} and {pdf}")
    return 0
