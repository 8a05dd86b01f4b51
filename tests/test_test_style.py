"""The tests themselves: no assertion call is joined to another expression with ``and`` or
``or`` (``np.testing.assert_allclose`` returns ``None``, so whatever follows its ``and`` never
runs, and an ``or`` hides which failed), and no comparison stands without an ``assert``. An
``assert a and b`` statement is one assertion, and stays allowed: pytest reports which operand
was false."""

import ast
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
#: pytest's helpers that assert, besides every function whose name starts with ``assert``.
PYTEST_ASSERTIONS = frozenset({"raises", "warns", "fail", "deprecated_call"})


def _is_assertion_call(node: ast.AST) -> bool:
    """A call of ``assert*`` (``np.testing.assert_allclose``, a test's own ``assert_png_and_svg``,
    ``self.assertEqual``) or of one of pytest's asserting helpers."""
    if not isinstance(node, ast.Call):
        return False
    func = node.func
    name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
    if name.lower().startswith("assert"):
        return True
    owner = func.value if isinstance(func, ast.Attribute) else None
    return name in PYTEST_ASSERTIONS and isinstance(owner, ast.Name) and owner.id == "pytest"


def style_problems(source: str, where: str = "<source>") -> list[str]:
    """One line per assertion call joined by ``and``/``or`` and per comparison left as a bare
    expression in ``source``."""
    problems = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.BoolOp) and any(_is_assertion_call(v) for v in node.values):
            op = "and" if isinstance(node.op, ast.And) else "or"
            problems.append(f"{where}:{node.lineno}: an assertion call joined with {op!r}: "
                            f"{ast.unparse(node)[:80]}")
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Compare):
            problems.append(f"{where}:{node.lineno}: a comparison without assert: {ast.unparse(node)[:80]}")
    return problems


@pytest.mark.parametrize("source", [
    "np.testing.assert_allclose(a, 1) and np.testing.assert_allclose(b, 2)",
    "assert_png_and_svg(p) or assert_only_files(d, p)",
    "x = ok and self.assertEqual(a, b)",
    "pytest.raises(ValueError, f) and g()",
    "assert torch.testing.assert_close(a, b) or True",
    "a == b",
])
def test_the_check_finds_a_joined_or_bare_assertion(source):
    assert len(style_problems(source)) == 1, source


@pytest.mark.parametrize("source", [
    "np.testing.assert_allclose(a, 1)\nnp.testing.assert_allclose(b, 2)",
    "assert a and b",
    "assert a == 1 or b == 2",
    "ok = assert_like and other",  # a name, not a call
    "x = a == b",
])
def test_the_check_leaves_single_assertions_alone(source):
    assert style_problems(source) == [], source


def test_no_test_joins_assertions_or_leaves_a_comparison_unasserted():
    problems = []
    for path in sorted(TESTS.rglob("*.py")):
        problems += style_problems(path.read_text(), str(path.relative_to(TESTS.parent)))
    assert problems == [], "\n".join(problems)
