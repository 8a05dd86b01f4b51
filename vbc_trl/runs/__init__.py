"""The run machinery, above the learners and the evaluation: the recipes' typed configs and
their checks (``schema``, ``config``), the command line's one-line errors and progress
(``cli``, ``progress``), the training session (``session``, ``batch_training``, ``finish``,
``stop_requests``), seeds' run directories (``seed_runs``), ``resume=`` (``resume``), run
states (``run_state``) and the run browser (``browser``, ``run_record``; ``python -m
vbc_trl.runs``)."""
