"""``python recipes/preference_front.py ...``: the package's
``vbc_trl.recipes.preference_front`` (installed as ``vbc-preference-front``), with the same flags."""

import sys

from vbc_trl.recipes.preference_front import main

if __name__ == "__main__":
    sys.exit(main())
