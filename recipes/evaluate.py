"""``python recipes/evaluate.py ...``: the package's
``vbc_trl.recipes.evaluate`` (installed as ``vbc-evaluate``), with the same flags."""

import sys

from vbc_trl.recipes.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
