"""``python -m gcs_tools.replay DIR``: the code is gcs_tools/results/replay.py."""

import sys

if __name__ == "__main__":
    from gcs_tools.results.replay import main

    sys.exit(main())
