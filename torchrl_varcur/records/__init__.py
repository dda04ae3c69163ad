"""A run's record and its readers, without torch or MuJoCo (spec section 13: records, not
checkpoints, are what a study keeps).

* :mod:`~torchrl_varcur.records.run_dir`: the files of a run directory (``config.yaml``,
  ``summary.json``, ``metrics.csv``, ``error.txt``, checkpoints; a pack's ``seed=<s>/``),
  their readers, a run's identity and the rules an attempt must pass (:func:`check_run_dir`);
* :mod:`~torchrl_varcur.records.metrics`: the per-cycle table (``metrics.csv``);
* :mod:`~torchrl_varcur.records.files`: atomic writes (torch only to save or load a
  checkpoint);
* :mod:`~torchrl_varcur.records.signals`: a scheduler's signals held over a write or a
  Slurm job, handled at the trainer's safe points;
* :mod:`~torchrl_varcur.records.labels`: the env label a run is filed under.

The sweep analysis (:mod:`torchrl_varcur.analysis`) reads records through these alone.
"""
