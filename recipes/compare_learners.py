"""``python recipes/compare_learners.py ...``: the package's
``vbc_trl.recipes.compare_learners`` (installed as ``vbc-compare-learners``), with the same flags."""

import sys

from vbc_trl.recipes.compare_learners import main

if __name__ == "__main__":
    sys.exit(main())
