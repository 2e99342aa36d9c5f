"""The ground-station tools: start a run, talk MAVLink to the vehicles, record, report.

Five sub-packages, each importing only those listed before it (tests/laws/test_layering.py):

- :mod:`gcs_tools.link`: the MAVLink client (a vehicle's link, the protocols, the tlog, the
  ``--gcs-out`` relay) and the command-line types of its addresses;
- :mod:`gcs_tools.results`: what a run shows, from its run folder (figures, report, plots,
  replay, the live view, exports); it reads tlogs with ``link``, and the live view listens
  to ``link``'s vehicle links;
- :mod:`gcs_tools.run`: launching and running a mission (the runner, the processes, their
  ports and CPUs) and the mission, fleet and monitor programs;
- :mod:`gcs_tools.sweeps`: many runs (parameter sweeps, Monte-Carlo seeds, a Dask cluster) and
  the acoustic study built on them;
- :mod:`gcs_tools.mavproxy`: the MAVProxy module; it imports no other part of the tools.

The modules here are the documented commands, kept at the paths the docs print; each only
calls its sub-package's ``main``: ``mission.py`` (``python gcs_tools/mission.py SCENARIO``
or ``python -m gcs_tools.mission``), ``fleet.py``, ``monitor.py``, ``report.py``,
``replay.py``, ``export.py``, ``shape_plot.py``, ``sweep.py``, ``acoustic_study.py``
(``python -m gcs_tools.NAME``) and ``mavproxy_auv.py`` (MAVProxy's ``module load
gcs_tools.mavproxy_auv``: ``mode AUTO``).

May import: :mod:`geometry`, :mod:`laws`, :mod:`comms` and :mod:`scenario`. Never the
autopilot's or the plant's modules: the ground station knows the vehicles only through
MAVLink (as a real GCS does), and starts the processes by command line. Nothing below
imports gcs_tools; only ``bench`` (the harnesses) may.
"""
