"""The GCS tools (gcs_tools: ports, processes, tlog, client, mission runner, monitor, sweep)
and the benchmark (bench)."""
