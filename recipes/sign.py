"""``python recipes/sign.py ...``: the package's ``vbc_trl.recipes.sign`` (installed as
``vbc-sign``), with the same arguments."""

import sys

from vbc_trl.recipes.sign import main

if __name__ == "__main__":
    sys.exit(main())
