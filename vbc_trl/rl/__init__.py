"""TorchRL: the env around the closed loop (``VisualServoEnv``), actors, the DSPG loss, episodes
rebuilt from collector batches, collectors (local and Ray), the training builders,
checkpoints, and the export of a checkpoint's policy (torch.export, ONNX) for
``vbc_trl.deploy``."""
