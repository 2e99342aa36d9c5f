"""``python -m gcs_tools.sweep SCENARIO``: the code is gcs_tools/sweeps/sweep.py."""

import sys

if __name__ == "__main__":
    from gcs_tools.sweeps.sweep import main

    sys.exit(main())
