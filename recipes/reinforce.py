"""``python recipes/reinforce.py [OVERRIDES]``: the package's reinforce training recipe
(``vbc_trl.recipes.reinforce``, installed as ``vbc-reinforce``), Hydra overrides and ``-m`` included."""

from vbc_trl.recipes.reinforce import run

if __name__ == "__main__":
    run()
