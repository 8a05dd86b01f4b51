"""``python recipes/dspg.py [OVERRIDES]``: the package's dspg training recipe
(``vbc_trl.recipes.dspg``, installed as ``vbc-dspg``), Hydra overrides and ``-m`` included."""

from vbc_trl.recipes.dspg import run

if __name__ == "__main__":
    run()
