"""``python -m gcs_tools.shape_plot RUN_DIR OUT.png``:
the code is gcs_tools/results/corner_plot.py."""

import sys

if __name__ == "__main__":
    from gcs_tools.results.corner_plot import main

    sys.exit(main())
