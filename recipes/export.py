"""``python recipes/export.py CKPT OUT_DIR``: the package's ``vbc_trl.recipes.export``
(installed as ``vbc-export``), with the same arguments."""

import sys

from vbc_trl.recipes.export import main

if __name__ == "__main__":
    sys.exit(main())
