"""The shape of `shared/coordination`: small modules, each depending only on those below
it, none reaching up into `services` or `workers`, and no module-level mutable state
without an owner."""

import ast
import pathlib

import robomorph.shared.coordination

PACKAGE = pathlib.Path(robomorph.shared.coordination.__file__).parent
LINES = 300
# a module may be longer with a reason
LONGER = {
    "embedded.py": "one class, the in-process transport's whole loop, read top to bottom",
    "evaluation.py": "the task body for one design and for a batch, sharing their read, "
    "check and compile steps",
}
# module-level objects that hold state, and who owns it
OWNED = {
    ("evolution_state.py", "ENGINES"): "the process's engine cache (see EngineCache)",
}


def _modules():
    return sorted(p for p in PACKAGE.glob("*.py") if p.name != "__init__.py")


def _imports(path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "robomorph.shared.coordination":
                yield from (f"robomorph.shared.coordination.{a.name}" for a in node.names)
            else:
                yield node.module


def test_no_module_is_over_300_lines_without_a_reason():
    long = {p.name: n for p in _modules() if (n := len(p.read_text().splitlines())) > LINES}
    assert set(long) <= set(LONGER), long
    assert all(n <= LINES + 20 for n in long.values()), long


def test_nothing_here_imports_the_services_or_the_workers():
    for path in _modules():
        up = [m for m in _imports(path) if m.split(".")[1:2] in (["services"], ["workers"])]
        assert not up, (path.name, up)


def test_the_modules_import_each_other_without_a_cycle():
    deps = {
        p.stem: {
            m.split(".")[3] for m in _imports(p) if m.startswith("robomorph.shared.coordination.")
        }
        for p in _modules()
    }
    done: set[str] = set()

    def visit(name, path=()):
        assert name not in path, " -> ".join((*path, name))
        if name not in done:
            for dep in deps.get(name, ()):
                visit(dep, (*path, name))
            done.add(name)

    for name in deps:
        visit(name)


def _module_level_state(path):
    mutable = (ast.Dict, ast.List, ast.Set, ast.DictComp, ast.ListComp, ast.SetComp)
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Global):  # a function that rebinds a module's name
            yield from node.names
    for node in tree.body:
        if isinstance(node, ast.Assign | ast.AnnAssign) and node.value is not None:
            value = node.value
            called = isinstance(value, ast.Call) and isinstance(value.func, ast.Name)
            if (
                isinstance(value, mutable)
                or (called and value.func.id[:1].isupper())
                or (called and value.func.id in ("dict", "list", "set", "defaultdict"))
            ):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                yield from (t.id for t in targets if isinstance(t, ast.Name))


def test_module_level_state_has_a_named_owner():
    found = {(p.name, name) for p in _modules() for name in _module_level_state(p)}
    assert found <= set(OWNED), found - set(OWNED)
