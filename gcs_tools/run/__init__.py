"""Launching and running a mission: imports :mod:`gcs_tools.link` and :mod:`gcs_tools.results`.

- :mod:`~gcs_tools.run.mission` (the command line of ``python gcs_tools/mission.py``),
  :mod:`~gcs_tools.run.runner` (a run's phases and recording) with its parts:
  :mod:`~gcs_tools.run.modes` (the processes spawned, or running vehicles attached, and then
  the end from :mod:`~gcs_tools.run.telemetry_end`), :mod:`~gcs_tools.run.loss` (``--on-loss``:
  abort, continue, restart; rejoining), :mod:`~gcs_tools.run.notices` (the STATUSTEXTs and
  silences it tells the operator of); :mod:`~gcs_tools.run.configure` (a vehicle's mission,
  parameters and arming), :mod:`~gcs_tools.run.progress` (the live status line),
  :mod:`~gcs_tools.run.options` (what a run is asked to do, exit statuses);
- :mod:`~gcs_tools.run.launch` (the processes' command lines and CPUs, with
  :mod:`~gcs_tools.run.placement` and :mod:`~gcs_tools.run.ports`),
  :mod:`~gcs_tools.run.processes` (child processes that die with their parent);
- :mod:`~gcs_tools.run.fleet` (``python -m gcs_tools.fleet``: the processes for a ground
  station of your own) and :mod:`~gcs_tools.run.monitor` (``python -m gcs_tools.monitor``:
  watch running vehicles, or the run of a mission.py folder).
"""
