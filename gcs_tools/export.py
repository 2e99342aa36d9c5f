"""``python -m gcs_tools.export DIR --format FORMAT``: the code is gcs_tools/results/export.py."""

import sys

if __name__ == "__main__":
    from gcs_tools.results.export import main

    sys.exit(main())
