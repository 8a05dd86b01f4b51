"""The run's TorchRL logger, each backend for real into a temporary run directory and
offline: the scalars of three epochs and the flattened config as hyperparameters are read
back with the backend's own reader (the CSV files, TensorBoard's ``EventAccumulator``, the
protobuf records of W&B's offline ``.wandb`` file, ``MlflowClient`` on the SQLite store) and
equal what was logged."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from factories import recipe_config, with_overrides
from recipe_runs import read_scalar, tensorboard_hparams, tensorboard_scalars

from vbc_trl.rl.tracking import close_logger, flat_hparams, logger_location
from vbc_trl.rl.training import log_metrics, make_logger

#: Three epochs of namespaced metrics (a NaN return: a PPO batch in which no episode ended).
EPOCHS = [
    {"epoch": 1, "frames": 32, "train/return": -4.5, "train/lr": 3e-4, "eval/cycles_mean": 41.0},
    {"epoch": 2, "frames": 64, "train/return": math.nan, "train/lr": 2e-4, "eval/cycles_mean": 37.5},
    {"epoch": 3, "frames": 96, "train/return": -1.25, "train/lr": 1e-4, "eval/cycles_mean": 30.0},
]
SCALARS = ("train/return", "train/lr", "eval/cycles_mean")


def _expected(name: str, stored=float) -> list[tuple[int, float]]:
    """``(frames, value)`` of ``name`` in each epoch, the value as the backend stores it."""
    return [(m["frames"], float(stored(m[name]))) for m in EPOCHS]


def _same(rows, expected) -> bool:
    return len(rows) == len(expected) and all(
        s == es and (v == ev or (math.isnan(v) and math.isnan(ev)))
        for (s, v), (es, ev) in zip(rows, expected, strict=True))


@pytest.fixture
def logged(tmp_path, monkeypatch, request):
    """``(config, run_dir)`` after a run's logger of backend ``request.param`` logged
    ``EPOCHS`` and was closed."""
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    for name in ("WANDB_DIR", "WANDB_CONFIG_DIR", "WANDB_CACHE_DIR", "WANDB_DATA_DIR"):
        monkeypatch.setenv(name, str(tmp_path / "wandb_home"))
    cfg = with_overrides(recipe_config("ppo"), **{"logger.backend": request.param})
    run_dir = tmp_path / "ppo_hard_seed0_20261215-000000"
    logger = make_logger(cfg, run_dir)
    for metrics in EPOCHS:
        log_metrics(logger, metrics)
    close_logger(logger)
    return cfg, run_dir


def test_flat_hparams_are_every_leaf_of_the_config_once():
    """Walking each ``a.b.c`` key down the nested config finds the value it holds."""
    cfg = recipe_config("dspg")
    flat = flat_hparams(cfg)
    leaves = []

    def walk(node, path):
        for key, value in node.items():
            if isinstance(value, dict):
                walk(value, [*path, key])
            else:
                leaves.append(".".join([*path, key]))

    walk(cfg, [])
    assert sorted(flat) == sorted(leaves)
    for key, value in flat.items():
        node = cfg
        for part in key.split("."):
            node = node[part]
        assert value == ("" if node is None else str(node) if isinstance(node, list) else node), key
    assert flat["policy.hidden"] == "[20, 40]" and flat["loss.w_fluctuation_max"] == ""


@pytest.mark.parametrize("logged", ["csv"], indirect=True)
def test_csv_logs_the_scalars_and_the_config(logged):
    cfg, run_dir = logged
    assert logger_location(cfg["logger"], run_dir) == str(run_dir / "logs")
    for name in SCALARS:
        assert _same(read_scalar(run_dir, name), _expected(name)), name
    text = (run_dir / "logs" / "texts" / "hparams0.txt").read_text()
    assert text.splitlines() == [f"{k}: {v}" for k, v in sorted(flat_hparams(cfg).items())]


@pytest.mark.parametrize("logged", ["tensorboard"], indirect=True)
def test_tensorboard_logs_the_scalars_and_the_config(logged):
    cfg, run_dir = logged
    logs = Path(logger_location(cfg["logger"], run_dir))
    assert logs == run_dir / "logs"
    for name in SCALARS:
        assert _same(tensorboard_scalars(logs, name), _expected(name, np.float32)), name
    assert tensorboard_hparams(logs) == flat_hparams(cfg)


def _wandb_records(path: Path):
    """The records of a ``.wandb`` file: a ``:W&B`` header, then LevelDB's log format (32 KiB
    blocks of chunks, each a 7-byte header ``crc32, length, type``: 1 full, 2 first, 3 middle,
    4 last), each record one of wandb's ``Record`` protobufs."""
    from wandb.proto.wandb_internal_pb2 import Record

    data, block = path.read_bytes(), 32 * 1024
    assert data[:4] == b":W&B"
    pos, chunks = 7, []
    while pos + 7 <= len(data):
        left = block - pos % block
        _, length, kind = struct.unpack("<IHB", data[pos:pos + 7]) if left >= 7 else (0, 0, 0)
        if kind == 0:  # the zero padding at a block's end
            pos += left
            continue
        chunks.append(data[pos + 7:pos + 7 + length])
        pos += 7 + length
        if kind in (1, 4):
            yield Record.FromString(b"".join(chunks))
            chunks = []


@pytest.mark.parametrize("logged", ["wandb"], indirect=True)
def test_wandb_logs_the_scalars_and_the_config_offline(logged):
    cfg, run_dir = logged
    (run_file,) = Path(logger_location(cfg["logger"], run_dir)).glob("offline-run-*/run-*.wandb")
    config, history, names = {}, [], []
    for record in _wandb_records(run_file):
        kind = record.WhichOneof("record_type")
        if kind == "run":
            names.append((record.run.display_name, record.run.project))
        elif kind == "config":
            config.update({item.key: json.loads(item.value_json) for item in record.config.update})
        elif kind == "history":
            history.append({"/".join(item.nested_key) or item.key: json.loads(item.value_json)
                            for item in record.history.item})
    assert names[0] == (run_dir.name, cfg["logger"]["project"])
    assert {k: config[k] for k in flat_hparams(cfg)} == flat_hparams(cfg)
    for name in SCALARS:
        rows = [(row[f"{name.split('/')[0]}/step"], row[name]) for row in history if name in row]
        assert _same([(s, math.nan if v == "NaN" else v) for s, v in rows], _expected(name)), name


@pytest.mark.parametrize("logged", ["mlflow"], indirect=True)
def test_mlflow_logs_the_scalars_and_the_config_into_the_run_directory(logged):
    from mlflow.tracking import MlflowClient

    cfg, run_dir = logged
    uri = logger_location(cfg["logger"], run_dir)
    assert uri == f"sqlite:///{run_dir / 'mlflow.db'}" and (run_dir / "mlflow.db").is_file()
    client = MlflowClient(uri)
    experiment = client.get_experiment_by_name(cfg["logger"]["project"])
    (run,) = client.search_runs([experiment.experiment_id])
    assert run.info.run_name == run_dir.name and run.info.status == "FINISHED"
    assert run.data.params == {k: str(v) for k, v in flat_hparams(cfg).items()}
    for name in SCALARS:
        history = sorted((m.step, m.value) for m in client.get_metric_history(run.info.run_id, name))
        assert _same(history, _expected(name)), name


def test_no_backend_is_no_logger(tmp_path):
    cfg = with_overrides(recipe_config("ppo"), **{"logger.backend": ""})
    assert make_logger(cfg, tmp_path) is None
    log_metrics(None, EPOCHS[0])  # logging to no logger is a no-op
    assert list(tmp_path.iterdir()) == []
