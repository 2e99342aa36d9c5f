"""``python -m gcs_tools.monitor``: the code is gcs_tools/run/monitor.py."""

import sys

if __name__ == "__main__":
    from gcs_tools.run.monitor import main

    sys.exit(main())
