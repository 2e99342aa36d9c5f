"""Many runs: the top floor of gcs_tools (imports :mod:`gcs_tools.run`, :mod:`gcs_tools.results`).

- :mod:`~gcs_tools.sweeps.sweep` (``python -m gcs_tools.sweep``: parameter sweeps and
  Monte-Carlo seeds, here or on a Dask cluster), :mod:`~gcs_tools.sweeps.cluster` (where the
  runs go), :mod:`~gcs_tools.sweeps.task` (one run on a worker),
  :mod:`~gcs_tools.sweeps.stats` (the statistics and the report);
- :mod:`~gcs_tools.sweeps.acoustic_study` (``python -m gcs_tools.acoustic_study``: the
  acoustic-channel study of docs/acoustic.md, built on the sweep).
"""
