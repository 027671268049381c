"""Package layout: no import cycles, and the robot registry independent of the URDF generator."""

import ast
import subprocess
import sys
from pathlib import Path

import pdsc

PACKAGE = Path(pdsc.__file__).parent


def _module_name(path):
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path, top_level_only):
    """The pdsc modules ``path`` imports (relative and absolute), at module level or anywhere."""
    tree = ast.parse(path.read_text())
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    found = set()
    for node in nodes:
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            targets = [target] + [f"{target}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        else:
            continue
        found.update(t for t in targets if t.split(".")[0] == "pdsc")
    return found


def _graph(top_level_only=True):
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {name: {t for t in _imports(path, top_level_only) if t in modules and t != name}
            for name, path in modules.items()}


def _cycle(graph):
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        state[node] = "done"
        stack.pop()
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycle_at_module_level():
    # Package __init__ files re-export their submodules; an edge into one's own package is not a cycle.
    graph = {m: {t for t in deps if not m.startswith(t + ".")} for m, deps in _graph().items()}
    assert _cycle(graph) is None


def test_generator_never_imports_the_robot_and_the_robot_not_the_generator_at_import():
    assert not {"pdsc.model.robot"} & _graph(top_level_only=False)["pdsc.model.urdf_gen"]
    assert "pdsc.model.urdf_gen" not in _graph()["pdsc.model.robot"]
    code = ("import sys, pdsc.model.robot; assert 'pdsc.model.urdf_gen' not in sys.modules and 'yourdfpy' not in sys.modules; "
            "import pdsc.model.urdf_gen")
    subprocess.run([sys.executable, "-c", code], check=True)
