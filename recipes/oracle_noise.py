"""``python recipes/oracle_noise.py ...``: the package's ``vbc_trl.recipes.oracle_noise``
(installed as ``vbc-oracle-noise``), with the same flags."""

import sys

from vbc_trl.recipes.oracle_noise import main

if __name__ == "__main__":
    sys.exit(main())
