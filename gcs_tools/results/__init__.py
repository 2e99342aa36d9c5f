"""What a run shows, from its run folder: imports :mod:`gcs_tools.link` only (tlogs, and the
live view's vehicle links).

- :mod:`~gcs_tools.results.analysis`: the figures from the tlog alone, and
  :mod:`~gcs_tools.results.truth` (the plant's truth.tlog, navigation errors);
- :mod:`~gcs_tools.results.report` (``python -m gcs_tools.report DIR``: telemetry.csv,
  summary.json; its ``safety`` from :mod:`~gcs_tools.results.safety_report`);
- on paths with corners :mod:`~gcs_tools.results.corner_figures` (the formation's figures on
  the straight parts and in the turns) and :mod:`~gcs_tools.results.corner_plot` (their
  figure, ``plot_shape.png``; ``python -m gcs_tools.shape_plot``);
- plots: :mod:`~gcs_tools.results.plots` (the paper's Fig. 3.4), :mod:`~gcs_tools.results.nav_plots`
  (navigation against truth), :mod:`~gcs_tools.results.map_view` (the map convention);
- :mod:`~gcs_tools.results.replay` (replay.html, its data from
  :mod:`~gcs_tools.results.replay_data`), :mod:`~gcs_tools.results.live` (the same view served
  while a run goes on, ``--live``) and :mod:`~gcs_tools.results.export` (``python -m
  gcs_tools.export DIR --format mcap|gpx|kml|geojson``).
"""
