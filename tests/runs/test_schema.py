"""The typed schema of the recipes' configs: the YAML files compose onto it into the same
plain dict as without it, every field is typed and documented, and the keys beyond it are
found wherever they are appended."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import re
from pathlib import Path

import pytest
from factories import CONFIG_DIR, recipe_config, with_overrides
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from vbc_trl.runs import schema
from vbc_trl.store.options import LEARNERS


def _compose(config_dir, learner: str):
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
        return compose(config_name=learner)


def _leaves(cfg: dict, prefix: str = ""):
    for key, value in cfg.items():
        if isinstance(value, dict):
            yield from _leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


@pytest.mark.parametrize("learner", LEARNERS)
def test_the_yaml_files_compose_onto_the_schema_into_the_same_plain_dict(learner, tmp_path):
    """Composed without the schema (its line dropped from the defaults list) and with it,
    the resolved configs are equal, and with it no value is left ``MISSING``."""
    typed = _compose(CONFIG_DIR, learner)
    assert OmegaConf.get_type(typed) is schema.SCHEMAS[learner]
    assert OmegaConf.missing_keys(typed) == set()
    for path in Path(CONFIG_DIR).glob("*.yaml"):
        text = path.read_text()
        untyped = re.sub(r"\n  - base_\w+ .*", "", text)
        assert (untyped != text) == (path.stem in LEARNERS)
        (tmp_path / path.name).write_text(untyped)
    plain = OmegaConf.to_container(_compose(tmp_path, learner), resolve=True)
    assert OmegaConf.to_container(typed, resolve=True) == plain
    assert list(_leaves(recipe_config(learner))) == list(_leaves(plain))


def _classes():
    return [c for _, c in inspect.getmembers(schema, inspect.isclass)
            if dataclasses.is_dataclass(c) and c.__module__ == schema.__name__]


def test_every_field_has_a_type_and_a_line_of_doc():
    """CleanRL's way: each value field is followed by its doc string; each group a class
    with a docstring."""
    tree = ast.parse(inspect.getsource(schema))
    documented = {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            body = node.body
            documented[node.name] = {
                field.target.id for field, after in zip(body, body[1:], strict=False)
                if isinstance(field, ast.AnnAssign) and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)
            }
    for cls in _classes():
        assert cls.__doc__ and not cls.__doc__.startswith(cls.__name__ + "("), cls
        own = {f.name for f in dataclasses.fields(cls) if not dataclasses.is_dataclass(f.default_factory)}
        inherited = set().union(*(documented.get(b.__name__, set()) for b in cls.__mro__[1:]))
        assert own <= documented[cls.__name__] | inherited, (cls.__name__, own - documented[cls.__name__])


@pytest.mark.parametrize("learner", LEARNERS)
def test_every_key_of_a_config_has_words_for_what_it_allows(learner):
    for key, _ in _leaves(recipe_config(learner)):
        assert schema.allowed_type(learner, key), key
    assert schema.allowed_type(learner, "policy.hidden[1]") == "an integer"
    assert schema.allowed_type(learner, "env") == "a group of keys"
    assert schema.allowed_type(learner, "optim.momentum") is None
    assert schema.allowed_type(learner, "seed.x") is None


def test_unknown_keys_are_found_at_every_depth():
    cfg = recipe_config("ppo")
    assert list(schema.unknown_keys(cfg, "ppo")) == []
    bad = with_overrides(cfg, **{"optim.momentum": 0.9, "model": {"depth": 3}})
    bad["critic"]["activation"] = "relu"
    found = {key: (value, allowed) for key, value, allowed in schema.unknown_keys(bad, "ppo")}
    assert found == {"optim.momentum": (0.9, ["name", "lr", "anneal_lr", "max_grad_norm"]),
                     "model": ({"depth": 3}, list(cfg)), "critic.activation": ("relu", ["hidden"])}
    # a key of another learner's schema is unknown to this one
    assert [k for k, *_ in schema.unknown_keys(with_overrides(cfg, **{"optim.epochs": 10}), "ppo")] == ["optim.epochs"]
    assert list(schema.unknown_keys(recipe_config("dspg"), "dspg")) == []
