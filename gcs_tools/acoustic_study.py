"""``python -m gcs_tools.acoustic_study``: the code is gcs_tools/sweeps/acoustic_study.py."""

import sys

if __name__ == "__main__":
    from gcs_tools.sweeps.acoustic_study import main

    sys.exit(main())
