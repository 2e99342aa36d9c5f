"""``python -m gcs_tools.fleet SCENARIO``: the code is gcs_tools/run/fleet.py."""

import sys

if __name__ == "__main__":
    from gcs_tools.run.fleet import main

    sys.exit(main())
