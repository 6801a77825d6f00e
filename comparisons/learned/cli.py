"""``handeye-opt train``: fit the ``lstm`` or ``lstm-fixed`` network on recordings and write the model file.

This module only registers the command, so that ``handeye-opt --help`` and ``train --help`` do not load
torch (~2 s); the work is in :mod:`._train_command`.
"""

from __future__ import annotations

import argparse

from .config import METHODS


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``train`` command."""
    p = subparsers.add_parser(
        "train",
        help="train a learned hand-eye model (lstm, lstm-fixed)",
        description=(
            "Train the seed paper's LSTM hand-eye network (lstm) or its predecessor (lstm-fixed) on "
            "recordings with images, kinematics and keypoints; writes MODEL.pt and a loss-curve figure "
            "(MODEL-loss.png/.pdf). Without --val the last val_fraction of each training recording validates."
        ),
    )
    p.add_argument("--method", "-m", required=True, choices=METHODS, help="which loss to train")
    p.add_argument("--train", nargs="+", required=True, metavar="REC", help="training recordings (.h5)")
    p.add_argument("--val", nargs="+", default=[], metavar="REC", help="validation recordings (.h5)")
    p.add_argument("--output", "-o", required=True, metavar="MODEL.pt", help="model file to write")
    p.add_argument("--epochs", type=int, help="epochs (default 50, as in the paper)")
    p.add_argument("--seed", type=int, help="seed of initialisation and shuffling (default 0)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="training setting, e.g. --set image_size=640x360 (see docs/methods/learned.md)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted training from MODEL.pt.state (written after every epoch) up to --epochs",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=_run_train)


def _run_train(args: argparse.Namespace) -> int:
    from ._train_command import run_train

    return run_train(args)
