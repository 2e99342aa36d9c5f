"""``python -m gcs_tools.report DIR``: the code is gcs_tools/results/report.py."""

import sys

if __name__ == "__main__":
    from gcs_tools.results.report import main

    sys.exit(main())
