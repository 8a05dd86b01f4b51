"""``python recipes/ppo.py [OVERRIDES]``: the package's ppo training recipe
(``vbc_trl.recipes.ppo``, installed as ``vbc-ppo``), Hydra overrides and ``-m`` included."""

from vbc_trl.recipes.ppo import run

if __name__ == "__main__":
    run()
