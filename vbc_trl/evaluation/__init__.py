"""Judging controllers: paired TorchRL rollouts of any policy or checkpoint on seeded starts,
the oracle bound, per-episode metrics and paired statistics, start files, plots, MCAP for
Foxglove, and the report writers."""
