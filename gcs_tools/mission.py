"""``python gcs_tools/mission.py SCENARIO [--out DIR]`` (or ``python -m gcs_tools.mission``):
the code is gcs_tools/run/mission.py."""

import sys

if __name__ == "__main__":
    from gcs_tools.run.mission import main

    sys.exit(main())
