"""The experiment tracker of a training run: one of TorchRL's loggers (``CSVLogger``,
``TensorboardLogger``, ``WandbLogger``, ``MLFlowLogger``) opened on the run directory, the
run's resolved config flattened into its hyperparameters, and where the logger writes (for the
run's summary).

Nothing reaches the network unless the config says so: W&B runs offline
(``logger.wandb_mode``) into ``<run>/wandb`` (``wandb sync`` uploads it later), MLflow writes
the SQLite store ``<run>/mlflow.db`` unless ``logger.mlflow_uri`` names another. The loggers
are built here rather than by TorchRL's ``get_logger``, which points MLflow at a ``file:``
store (refused by MLflow 3.10 and later) and passes W&B neither a mode nor a project."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from torchrl.record.loggers import Logger

#: The experiment name of the CSV and TensorBoard logs: ``<run>/logs``.
LOG_FOLDER = "logs"


def mlflow_uri(logger_cfg: Mapping, run_dir: Path) -> str:
    """``logger.mlflow_uri``, or the SQLite store ``<run>/mlflow.db`` when it is empty."""
    return logger_cfg["mlflow_uri"] or f"sqlite:///{(Path(run_dir) / 'mlflow.db').resolve()}"


def logger_location(logger_cfg: Mapping, run_dir: Path) -> str:
    """Where the ``logger.backend`` of a run in ``run_dir`` writes: a folder, or MLflow's
    tracking URI."""
    backend = logger_cfg["backend"]
    if backend == "mlflow":
        return mlflow_uri(logger_cfg, run_dir)
    return str(Path(run_dir) / ("wandb" if backend == "wandb" else LOG_FOLDER))


def open_logger(logger_cfg: Mapping, run_dir: Path) -> Logger:
    """The TorchRL logger of ``logger.backend`` for the run in ``run_dir``: CSV or TensorBoard
    files in ``<run>/logs``; a W&B run named after the run directory in project
    ``logger.project``; an MLflow run named after the run directory in the experiment
    ``logger.project`` (its artifacts in ``<run>/mlartifacts`` when the store is
    ``<run>/mlflow.db``)."""
    run_dir = Path(run_dir)
    backend = logger_cfg["backend"]
    if backend == "csv":
        from torchrl.record.loggers import CSVLogger

        return CSVLogger(exp_name=LOG_FOLDER, log_dir=str(run_dir))
    if backend == "tensorboard":
        from torchrl.record.loggers import TensorboardLogger

        return TensorboardLogger(exp_name=LOG_FOLDER, log_dir=str(run_dir))
    if backend == "wandb":
        from torchrl.record.loggers import WandbLogger

        # wandb stores the installed packages itself (files/requirements.txt); TorchRL's copy
        # would sit in the config under "env", beside the run's own env group
        return WandbLogger(exp_name=run_dir.name, save_dir=str(run_dir), project=logger_cfg["project"],
                           mode=logger_cfg["wandb_mode"], log_env_packages=False)
    if backend == "mlflow":
        import mlflow
        from torchrl.record.loggers import MLFlowLogger

        artifacts = None if logger_cfg["mlflow_uri"] else (run_dir / "mlartifacts").resolve().as_uri()
        logger = MLFlowLogger(exp_name=logger_cfg["project"], tracking_uri=mlflow_uri(logger_cfg, run_dir),
                              artifact_location=artifacts)
        mlflow.set_tag("mlflow.runName", run_dir.name)
        return logger
    raise ValueError(f"logger.backend={backend!r} has no logger")


def close_logger(logger: Logger) -> None:
    """Flush and close ``logger``'s files; an MLflow run is ended too (TorchRL's ``close``
    leaves it running, and MLflow starts no second run in a process while one runs)."""
    from torchrl.record.loggers import MLFlowLogger

    logger.close()
    if isinstance(logger, MLFlowLogger):
        import mlflow

        mlflow.end_run()


def flat_hparams(config: Mapping, prefix: str = "") -> dict[str, bool | int | float | str]:
    """``config`` as one level of ``a.b.c`` keys, each value a bool, number or string (what
    TensorBoard's and MLflow's hyperparameters take): a list becomes its text, an empty value
    ``""``."""
    flat: dict[str, bool | int | float | str] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flat_hparams(value, f"{name}."))
        elif value is None:
            flat[name] = ""
        elif isinstance(value, (bool, int, float, str)):
            flat[name] = value
        else:
            flat[name] = str(list(value))
    return flat
