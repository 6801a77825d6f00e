"""Learned methods in a comparison: trained once per training set, shared by the cases, history kept (Fig. 4b)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from synthetic import synthetic_recording

from comparisons import CompareConfig, compare
from comparisons.cases import Case, RecordingSpec
from comparisons.runner import plan
from handeye_opt import load_estimate, save_recording

pytest.importorskip("comparisons.learned", reason="the learned package is absent")


def _with_images(n: int, seed: int):
    rec = synthetic_recording(n, seed)
    images = np.random.default_rng(seed).integers(0, 255, size=(n, 27, 48), dtype=np.uint8)
    return dataclasses.replace(rec, images=images)


def test_a_refused_training_recording_is_named_by_its_case_label(tmp_path):
    # the training said "training recording 2 ('synthetic')": the recording's internal name, which every
    # simulated file shares
    save_recording(_with_images(64, 7), tmp_path / "long.h5")
    save_recording(_with_images(10, 8), tmp_path / "short.h5")
    save_recording(_with_images(64, 9), tmp_path / "scene.h5")
    training = (RecordingSpec(path=str(tmp_path / "long.h5")), RecordingSpec(path=str(tmp_path / "short.h5")))
    case = Case("s", RecordingSpec(path=str(tmp_path / "scene.h5")), training=training)
    settings = {"lstm": {"epochs": 1, "sequence_length": 16, "stride": 8}}
    config = CompareConfig(cases=(case,), methods=("lstm",), training=settings, figures=False)
    (record,) = compare(config, tmp_path / "out", progress=False).summary.records
    assert record["status"] == "failed" and "training recording 2" in record["error"], record["error"]
    assert "(recordings: training 1 = long, 2 = short; validation 1 = scene)" in record["error"]


@pytest.mark.slow
def test_one_training_serves_every_case_that_names_it(tmp_path):
    for name, seed in (("train", 7), ("s1", 8), ("s2", 9)):
        save_recording(_with_images(64, seed), tmp_path / f"{name}.h5")
    training = (RecordingSpec(path=str(tmp_path / "train.h5")),)
    cases = tuple(Case(n, RecordingSpec(path=str(tmp_path / f"{n}.h5")), training=training) for n in ("s1", "s2"))
    settings = {"lstm": {"epochs": 2, "sequence_length": 16, "stride": 8}}
    config = CompareConfig(cases=cases, methods=("lstm",), training=settings, figures=False)
    result = compare(config, tmp_path / "out", progress=False)
    assert [r["status"] for r in result.summary.records] == ["ok", "ok"]
    models = sorted((tmp_path / "out" / "models").glob("*.pt"))
    assert len(models) == 1, "the two cases share one training set, so one model"
    assert {r["model"] for r in result.summary.records} == {str(models[0])}
    history = result.summary.records[0]["training_history"]
    assert len(history["val_px"]) == 2 and np.isfinite(history["val_px"]).all()
    assert json.loads(models[0].with_suffix(".json").read_text())["history"] == history
    assert result.summary.records[0]["score"]["causal"] is True
    # a given model runs without training, like any scene method, and reproduces the trained run exactly
    given = CompareConfig(
        cases=(Case("s1", RecordingSpec(path=str(tmp_path / "s1.h5"))),),
        methods=("lstm",),
        params={"lstm": {"model": str(models[0])}},
        figures=False,
    )
    reused = compare(given, tmp_path / "given", progress=False)
    record = reused.summary.records[0]
    assert record["status"] == "ok" and record["source"] == "scene"
    T_given = load_estimate(tmp_path / "given" / "runs" / "s1" / "lstm" / "estimate.h5").T_cam_ecm
    T_trained = load_estimate(tmp_path / "out" / "runs" / "s1" / "lstm" / "estimate.h5").T_cam_ecm
    np.testing.assert_array_equal(T_given, T_trained)
    # a new training setting re-trains (a second model) and re-runs both cases; nothing else changes
    again = compare(
        dataclasses.replace(config, training={"lstm": {**settings["lstm"], "epochs": 1}}),
        tmp_path / "out",
        progress=False,
    )
    assert again.summary.executed == 2 and len(list((tmp_path / "out" / "models").glob("*.pt"))) == 2
    assert len(again.summary.records[0]["training_history"]["val_px"]) == 1


def _one_trained_case(folder, epochs: int) -> CompareConfig:
    """A compare of lstm on one scene, trained for ``epochs`` on one recording (both written to ``folder``)."""
    for name, seed in (("train", 7), ("s1", 8)):
        save_recording(_with_images(64, seed), folder / f"{name}.h5")
    training = (RecordingSpec(path=str(folder / "train.h5")),)
    return CompareConfig(
        cases=(Case("s1", RecordingSpec(path=str(folder / "s1.h5")), training=training),),
        methods=("lstm",),
        training={"lstm": {"epochs": epochs, "sequence_length": 16, "stride": 8}},
        figures=False,
    )


def test_an_interrupted_training_continues_from_its_last_epoch(tmp_path, monkeypatch):
    # Ctrl-C in a compare's training keeps the state of the last finished epoch (MODEL.pt.state); the next
    # compare trains only the epochs left, and ends with the weights of a training never interrupted
    import importlib

    import torch

    training_module = importlib.import_module("comparisons.learned.train")
    config = _one_trained_case(tmp_path, epochs=3)
    save_state = training_module.save_state

    def interrupted_after_epoch_2(path, state, *args):
        save_state(path, state, *args)
        if state.epochs_done == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(training_module, "save_state", interrupted_after_epoch_2)
    with pytest.raises(KeyboardInterrupt):
        compare(config, tmp_path / "out", progress=False)
    models = tmp_path / "out" / "models"
    assert [p.suffixes for p in models.iterdir()] == [[".pt", ".state"]], "no model, no marker: only the state"
    epochs = []
    train_epoch = training_module._train_epoch
    monkeypatch.setattr(training_module, "save_state", save_state)
    monkeypatch.setattr(training_module, "_train_epoch", lambda *a: epochs.append(a[-2]) or train_epoch(*a))
    resumed = compare(config, tmp_path / "out", progress=False)
    assert epochs == [3], "only the epoch left is trained"
    assert [r["status"] for r in resumed.summary.records] == ["ok"]
    (model,) = models.glob("*.pt")
    assert not list(models.glob("*.state")), "the state goes once the model and its marker are written"
    assert json.loads(model.with_suffix(".json").read_text())["resumed"] is True
    fresh = compare(config, tmp_path / "fresh", progress=False)
    (fresh_model,) = (tmp_path / "fresh" / "models").glob("*.pt")
    assert json.loads(fresh_model.with_suffix(".json").read_text())["resumed"] is False
    weights, fresh_weights = (torch.load(p, weights_only=False)["state_dict"] for p in (model, fresh_model))
    assert all(torch.equal(weights[k], fresh_weights[k]) for k in fresh_weights)
    history, fresh_history = ({k: v for k, v in r.summary.records[0]["training_history"].items() if k != "train_s"}
                              for r in (resumed, fresh))  # fmt: skip
    assert history == fresh_history


def test_a_damaged_training_state_is_trained_again_from_the_start(tmp_path, caplog, capsys):
    config = _one_trained_case(tmp_path, epochs=1)
    (task,) = plan(config, tmp_path / "out")
    state = tmp_path / "out" / "models" / (Path(task.train.model_path).name + ".state")
    state.parent.mkdir(parents=True)
    state.write_bytes(b"not a training state")
    result = compare(config, tmp_path / "out", progress=True)
    assert [r["status"] for r in result.summary.records] == ["ok"]
    bars = capsys.readouterr().err
    assert "training lstm" in bars and "train lstm:" in bars, "in-process, the training's own bar is shown"
    assert "training lstm from the start" in caplog.text and "not a handeye-opt training state" in caplog.text
    assert not state.exists()
