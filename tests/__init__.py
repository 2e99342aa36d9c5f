"""The test suite, grouped by what it checks (see each sub-package's docstring).

- ``laws``: the control, guidance and coordination laws against their math; the plant's
  dynamics; the scenario loader; comms' link models; the package layering (pure units, no
  processes).
- ``protocol``: MAVLink (and Zenoh) protocol behaviour of the real processes and codecs.
- ``e2e``: whole missions with the real plant, autopilots and ``mission.py``.
- ``faults``: bad input, link and process faults, fuzzing and security.
- ``tools``: the GCS tools (``gcs_tools``) and the benchmark (``bench``).
- ``helpers``: what several test modules share (process harnesses, stand-in processes).

``tests`` is a package so that test modules import their helpers as ``tests.helpers.*``:
pytest puts the repository root on ``sys.path`` (the first folder above ``tests/`` without
an ``__init__.py``), and subprocesses get it through their ``cwd`` or ``PYTHONPATH``.
"""
