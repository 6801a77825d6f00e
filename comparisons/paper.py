"""``compare --paper``: the seed paper's protocol on the simulated presets, beside its published figures.

Protocol (Pachtrachai et al., Sec. III-IV): two datasets, glove suturing (static ECM; 10,000 training and
3,000 validation images) and prostatectomy (moving ECM; 9,000 and 2,000); the networks are trained on
both training sets together and scored by the reprojection error of the instrument tips against the
detections, mean +- std per PSM, on the validation sets. Here each preset is simulated once and split in
the paper's proportions (10:3 and 9:2); ``lstm`` and ``lstm-fixed`` train on both training splits and
every method is scored on each validation split. The published numbers come from real da Vinci Si data
and DLC detections, so they are shown for reference, not as a like-for-like comparison.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from handeye_opt.errors import ValidationError

from .cases import Case, RecordingSpec
from .config import CompareConfig
from .tables import CORRECTION_NOTE, Table, psm_corrected, psm_stats

DATASETS = {"glove-suturing": (10, 3), "prostatectomy": (9, 2)}
"""Preset -> (training, validation) proportions of the paper's splits."""

PUBLISHED: dict[str, dict[str, tuple[tuple[float, float], tuple[float, float]] | None]] = {
    "lstm": {"glove-suturing": ((16.88, 6.12), (10.59, 5.01)), "prostatectomy": ((27.70, 16.01), (21.83, 12.86))},
    "lstm-fixed": {"glove-suturing": ((19.67, 7.39), (14.69, 9.73)), "prostatectomy": None},
}
"""The paper's reprojection errors (px, mean and std for PSM1, PSM2); ``None``: the paper reports the
previous network failing on prostatectomy ("yields unusable results")."""
PUBLISHED_LABELS = {"lstm": "proposed network", "lstm-fixed": "previous network"}


def split(frames: int, proportions: tuple[int, int]) -> int:
    """The first validation frame of a recording of ``frames`` frames split ``train:val`` in these proportions."""
    train, val = proportions
    first_val = round(frames * train / (train + val))
    if first_val < 1 or first_val >= frames:
        raise ValidationError(f"--frames {frames} is too few to split {train}:{val}; give at least {train + val}")
    return first_val


def paper_config(frames: int = 1300, seed: int = 0, **run: Any) -> CompareConfig:
    """The paper protocol's comparison: one case per preset (its validation split), training on both splits.

    ``frames`` is the glove-suturing recording's length; prostatectomy gets ``frames * 11 / 13`` (the
    paper's 13,000 : 11,000 images). ``run`` passes execution settings (``workers``, ``dask``) and other
    :class:`CompareConfig` fields (``methods``, ``params``, ``training``, ``figures``).
    """
    lengths = {"glove-suturing": int(frames), "prostatectomy": max(1, round(frames * 11 / 13))}
    training, cases = [], []
    for preset, proportions in DATASETS.items():
        n = lengths[preset]
        first_val = split(n, proportions)
        training.append(RecordingSpec(preset=preset, seed=seed, frames=n, images=True, stop=first_val))
    for preset, proportions in DATASETS.items():
        n = lengths[preset]
        scene = RecordingSpec(preset=preset, seed=seed, frames=n, images=True, start=split(n, proportions))
        cases.append(Case(name=f"{preset}-val-s{seed}", scene=scene, dataset=preset, training=tuple(training)))
    return CompareConfig(cases=tuple(cases), paper=True, **run)


def paper_table(records: Sequence[Mapping[str, Any]]) -> Table:
    """Our reprojection errors (simulated validation splits) beside the published ones (real data)."""
    datasets = list(DATASETS)
    rows = []
    for method in dict.fromkeys(r["method"] for r in records):
        runs = [r for r in records if r["method"] == method]
        if method not in PUBLISHED and not any(r["status"] == "ok" for r in runs):
            continue  # n/a or failed everywhere: the main tables give the reasons
        row = [method + ("+" if any(psm_corrected(r) for r in runs) else ""), "ours, simulated"]
        for dataset in datasets:
            ok = [r["score"] for r in runs if r["dataset"] == dataset and r["status"] == "ok"]
            other = [r for r in runs if r["dataset"] == dataset and r["status"] != "ok"]
            for psm in ("psm1", "psm2"):
                stats = psm_stats(ok, psm, "reproj_px")
                if stats is not None:
                    row.append(f"{stats.mean:.2f} +- {stats.std:.2f}")
                else:
                    row.append(other[0]["status"] if other else "-")
        rows.append(row)
        if method in PUBLISHED:
            published = [f"{PUBLISHED_LABELS[method]} ({method})", "published, real data"]
            for dataset in datasets:
                values = PUBLISHED[method][dataset]
                published += ["failed (paper)"] * 2 if values is None else [f"{m:.2f} +- {s:.2f}" for m, s in values]
            rows.append(published)
    return Table(
        title="The seed paper's protocol: reprojection error mean +- std (px); ours on simulated validation splits "
        "beside the paper's published figures on real data",
        groups=[("", 2)] + [(d, 2) for d in datasets],
        columns=["method", "source"] + ["PSM1", "PSM2"] * len(datasets),
        rows=rows,
        notes=[
            "Published rows: Pachtrachai et al., reprojection errors on real da Vinci Si recordings with DLC "
            "detections (glove suturing: 3,000 validation images; prostatectomy: 2,000). They are different (real) "
            "data: the numbers are shown for reference, not as a like-for-like comparison.",
            "Ours: the simulated presets split in the paper's proportions (10:3 and 9:2); learned methods trained "
            "on both training splits together; every method scored on the validation split.",
            "The paper reports the previous network failing on prostatectomy (unusable results). Methods that "
            "could not run on either split are left out here; the tables above give the reasons.",
            "Online methods are scored causally: frame t is scored with the prediction made from frames before t.",
        ]
        + ([CORRECTION_NOTE] if any(psm_corrected(r) for r in records) else []),
    )
