"""The layers of the project and their import rules, read from the source (nothing is run).

Layer 0 ``common`` (errors, suggestions, TOML) sits below the four layers of the design:
``plants`` (physics) <- ``controllers`` (state -> torques) <- ``study`` (experiments), and
``reports`` (reads stored results) beside ``study``. Inside ``controllers`` the template
layer (what the CoM should do) and the anchoring layer (how the body does it) never import
each other; only the composition root (``stack``, ``conformance``, ``registry`` and the
package ``__init__``) sees both. Every import counts, including those inside functions.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "plants", "controllers", "study", "reports")

#: module prefix -> the project prefixes it may import (its own prefix always allowed)
_CONTROLLERS_CORE = (
    "controllers.interface",
    "controllers.errors",
    "controllers.tolerances",
    "controllers.plugins",
)
RULES: list[tuple[str, tuple[str, ...]]] = [
    ("common", ("common",)),
    ("plants", ("common", "plants")),
    ("controllers.interface", ("common", "plants", *_CONTROLLERS_CORE)),
    ("controllers.errors", ("common", "plants", *_CONTROLLERS_CORE)),
    ("controllers.tolerances", ("common", "plants", *_CONTROLLERS_CORE)),
    ("controllers.plugins", ("common", "plants", *_CONTROLLERS_CORE)),
    ("controllers.solvers", ("common", "plants", *_CONTROLLERS_CORE, "controllers.solvers")),
    (
        "controllers.templates",
        ("common", "plants", *_CONTROLLERS_CORE, "controllers.templates"),
    ),
    (
        "controllers.anchoring",
        ("common", "plants", *_CONTROLLERS_CORE, "controllers.solvers", "controllers.anchoring"),
    ),
    ("controllers", ("common", "plants", "controllers")),
    ("study", ("common", "plants", "controllers", "study", "reports")),
    ("reports", ("common", "reports")),
]


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out[_module_name(path)] = path
    return out


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The project module ``name`` refers to (``pkg.mod.attr`` -> ``pkg.mod``), or None."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            names = [f"{base}.{a.name}" for a in node.names] + [base]
        for name in names:
            target = _resolve(name, modules)
            if target is not None and target != module:
                found.add(target)
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {m: _imports(m, p, modules) for m, p in modules.items()}


def _rule(module: str) -> tuple[str, tuple[str, ...]]:
    for prefix, allowed in RULES:
        if module == prefix or module.startswith(prefix + "."):
            return prefix, allowed
    raise AssertionError(f"no layer rule covers {module}")


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def test_every_import_follows_the_layer_rules():
    bad = []
    for module, targets in _graph().items():
        prefix, allowed = _rule(module)
        for target in sorted(targets):
            if not any(_within(target, a) for a in (prefix, *allowed)):
                bad.append(f"{module} imports {target}")
    assert not bad, "layer violations:\n" + "\n".join(bad)


def _is_parent_package(a: str, b: str) -> bool:
    """Importing a submodule runs its package ``__init__``: that implicit edge is no cycle."""
    return b.startswith(a + ".") or a.startswith(b + ".")


def test_there_is_no_import_cycle():
    graph = {m: {t for t in ts if not _is_parent_package(m, t)} for m, ts in _graph().items()}
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append([*stack[stack.index(nxt) :], nxt])
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize(
    "module, target, allowed",
    [
        ("reports.figures", "plants.model", False),
        ("controllers.templates.leap", "controllers.anchoring.mpc", False),
        ("controllers.anchoring.mpc", "controllers.templates.leap", False),
        ("controllers.anchoring.mpc", "controllers.solvers.qp", True),
        ("plants.model", "common.errors", True),
        ("common.errors", "plants.errors", False),
    ],
)
def test_the_rules_themselves_reject_what_they_should(module, target, allowed):
    """The rule table is not vacuous: known-bad pairs are refused, known-good accepted."""
    prefix, rule = _rule(module)
    assert any(_within(target, a) for a in (prefix, *rule)) is allowed
