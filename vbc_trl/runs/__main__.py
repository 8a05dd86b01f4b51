"""``python -m vbc_trl.runs [DIR] [--json]``: the run browser (``vbc_trl.runs.browser``)."""

import sys

from .browser import main

if __name__ == "__main__":
    sys.exit(main())
