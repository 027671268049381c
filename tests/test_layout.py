"""Package layout: one folder per stage of the data flow, each importing only the stages below it.

The imports are read from the source with :mod:`ast`, inside functions too (a function-level
import is an arrow like any other). The C++ sources in ``src/pdsc/`` mirror ``pdsc/`` path
for path. No module is longer than about 800 lines and no function longer than about 120,
in Python or in C++.
"""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

import pdsc

PACKAGE = Path(pdsc.__file__).parent
SOURCES = PACKAGE.parent / "src" / "pdsc"

#: The stages, lowest first. A module belongs to the last stage one of whose prefixes it
#: starts with; it may import its own stage and the stages listed before it.
STAGES = (
    ("pdsc.errors", "pdsc.plotting", "pdsc._native"),
    ("pdsc.util",),
    ("pdsc.model",),
    ("pdsc.motion",),
    ("pdsc.control",),
    ("pdsc.sim",),
    ("pdsc.experiments",),
    ("pdsc.paper",),
    ("pdsc.viz",),
    ("pdsc", "pdsc.api", "pdsc.cli", "pdsc.__main__"),
)

MAX_MODULE_LINES = 800
MAX_FUNCTION_LINES = 120


def _module_name(path, package=PACKAGE):
    rel = path.relative_to(package.parent).with_suffix("")
    parts = list(rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


#: Compiled modules of the package: no source to read, but arrows into them count.
EXTENSIONS = ("pdsc._native",)


def _modules(package=PACKAGE):
    return {_module_name(p, package): p for p in sorted(package.rglob("*.py"))}


def _imports(source, name, is_package, modules, top_level_only=False):
    """The modules of ``modules`` that ``source`` (the module ``name``) imports.

    ``from a import b`` is an arrow to ``a.b`` when that is a module, else to ``a``; an
    import of a name inside a module is an arrow to that module.
    """
    tree = ast.parse(source)
    package = name if is_package else name.rsplit(".", 1)[0]
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    targets = set()
    for node in nodes:
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            targets.update(f"{target}.{a.name}" if f"{target}.{a.name}" in modules else target
                           for a in node.names)
        elif isinstance(node, ast.Import):
            targets.update(a.name for a in node.names)
    found = set()
    for target in targets:
        while target not in modules and "." in target:
            target = target.rsplit(".", 1)[0]
        if target in modules and target != name:
            found.add(target)
    return found


def _graph(top_level_only=False, package=PACKAGE):
    modules = _modules(package)
    known = set(modules) | set(EXTENSIONS)
    return {name: _imports(path.read_text(), name, path.name == "__init__.py", known, top_level_only)
            for name, path in modules.items()}


def _stage(module, stages=STAGES):
    found = None
    for i, prefixes in enumerate(stages):
        for prefix in prefixes:
            if module == prefix or (prefix != "pdsc" and module.startswith(prefix + ".")):
                found = i
    if found is None:
        raise AssertionError(f"{module} belongs to no stage of tests/test_layout.py's STAGES")
    return found


def _upward(graph, stages=STAGES):
    """The arrows from a module to a module of a higher stage."""
    return sorted((a, b) for a, deps in graph.items() for b in deps if _stage(b, stages) > _stage(a, stages))


def _cycle(graph):
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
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


def _rooms(graph, depth=3):
    """The graph between rooms: a module of a sub-package counts as its folder
    (``pdsc.experiments.sweep.driver`` as ``pdsc.experiments.sweep``), a module at a stage's
    top as itself. An arrow into one's own enclosing package is not counted."""
    def room(m):
        return ".".join(m.split(".")[:depth])
    rooms = {}
    for a, deps in graph.items():
        ra = room(a)
        rooms.setdefault(ra, set()).update(
            room(b) for b in deps if room(b) != ra and not ra.startswith(room(b) + "."))
    return rooms


def _without_package_edges(graph):
    # A package's __init__ that re-exports its submodules is not a cycle with them.
    return {m: {t for t in deps if not m.startswith(t + ".")} for m, deps in graph.items()}


# -- the checkers, tested on small hand-made cases -------------------------------------------

def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_the_layering_check_sees_an_import_inside_a_function(tmp_path):
    root = tmp_path / "pdsc"
    (root / "model").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "plotting.py").write_text("")
    (root / "model" / "__init__.py").write_text("")
    (root / "model" / "robot.py").write_text("def f():\n    from pdsc.sim import engine\n")
    (root / "sim").mkdir()
    (root / "sim" / "__init__.py").write_text("")
    (root / "sim" / "engine.py").write_text("from pdsc import plotting\nfrom ..model.robot import f\n")
    graph = _graph(package=root)
    assert graph["pdsc.model.robot"] == {"pdsc.sim.engine"}
    assert graph["pdsc.sim.engine"] == {"pdsc.plotting", "pdsc.model.robot"}
    assert _graph(top_level_only=True, package=root)["pdsc.model.robot"] == set()
    assert _upward(graph) == [("pdsc.model.robot", "pdsc.sim.engine")]
    assert _cycle(graph) == ["pdsc.model.robot", "pdsc.sim.engine", "pdsc.model.robot"]
    assert _rooms(graph)["pdsc.model.robot"] == {"pdsc.sim.engine"}


def test_a_module_outside_every_stage_is_named():
    with pytest.raises(AssertionError, match="pdsc.newstage.thing belongs to no stage"):
        _stage("pdsc.newstage.thing")


# -- the package ----------------------------------------------------------------------------

def test_no_stage_imports_a_stage_above_it():
    assert _upward(_graph()) == []


def test_plotting_imports_nothing_of_pdsc():
    assert _graph()["pdsc.plotting"] == set()


def test_no_import_cycle_between_modules_counting_imports_inside_functions():
    assert _cycle(_without_package_edges(_graph())) is None


def test_no_import_cycle_between_rooms():
    # A sub-folder (experiments/sweep, control/stability, ...) is one room: nothing it
    # imports may lead back into it through a sibling.
    graph = _without_package_edges(_graph())
    assert _cycle(_rooms(graph)) is None
    assert _cycle(_rooms(graph, depth=2)) is None


def test_one_loader_of_the_compiled_module():
    importers = sorted(m for m, deps in _graph().items() if "pdsc._native" in deps)
    assert importers == ["pdsc.util.compiled"]


def test_every_module_declares_all():
    missing = [name for name, path in _modules().items()
               if path.name not in ("__main__.py",)
               and not any(isinstance(n, (ast.Assign, ast.AnnAssign))
                           and any(getattr(t, "id", None) == "__all__"
                                   for t in (n.targets if isinstance(n, ast.Assign) else [n.target]))
                           for n in ast.parse(path.read_text()).body)]
    assert missing == []


def _python_functions(path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.lineno, node.end_lineno - node.lineno + 1


_CPP_HEAD = re.compile(r"\)\s*(const\s*)?(noexcept\s*)?(override\s*)?(->\s*[\w:<>, ]+\s*)?\{$")


def _cpp_functions(text):
    """The function bodies of C++ source ``text`` as (first line, length): each ``{`` that
    ends a line closing a parameter list, up to its matching ``}``; lambdas and control
    statements count inside the function that holds them."""
    lines = text.splitlines()
    found, i = [], 0
    while i < len(lines):
        stripped = lines[i].split("//")[0].rstrip()
        head = stripped.lstrip()
        if (_CPP_HEAD.search(stripped) and not head.startswith(("if", "for", "while", "switch", "}", "else"))
                and "[" not in head.split("(")[0] and "=" not in head.split("(")[0]):
            depth, j = 0, i
            while j < len(lines):
                code = lines[j].split("//")[0]
                depth += code.count("{") - code.count("}")
                if depth <= 0:
                    break
                j += 1
            found.append((i + 1, j - i + 1))
            i = j + 1
        else:
            i += 1
    return found


def test_the_cpp_function_reader_measures_a_body():
    text = "int f(int a) {\n  if (a) {\n    return 1;\n  }\n  return 0;\n}\n\nvoid g() const {\n}\n"
    assert _cpp_functions(text) == [(1, 6), (8, 2)]


def _sources():
    yield from sorted(PACKAGE.rglob("*.py"))
    yield from sorted(p for p in SOURCES.rglob("*") if p.suffix in (".hpp", ".cpp"))


def test_no_module_longer_than_800_lines():
    long = {str(p.relative_to(PACKAGE.parent)): n for p in _sources()
            if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert long == {}


def test_no_function_longer_than_120_lines():
    long = []
    for path in _sources():
        rel = path.relative_to(PACKAGE.parent)
        if path.suffix == ".py":
            long += [(str(rel), name, n) for name, _, n in _python_functions(path) if n > MAX_FUNCTION_LINES]
        else:
            long += [(str(rel), line, n) for line, n in _cpp_functions(path.read_text()) if n > MAX_FUNCTION_LINES]
    assert long == []


#: C++ files with no Python module at the same path, and why.
CPP_WITHOUT_TWIN = {
    "sim/run_spec": "the packed run that pdsc/sim/native.py fills",
    "sim/integrators/integrator": "RADAU5 and Rosenbrock; the Python engine integrates with scipy",
    "sim/integrators/radau": "RADAU5, scipy's Radau ported to C++",
    "sim/integrators/rosenbrock": "Boost.Odeint's rosenbrock4",
}


def test_each_cpp_file_has_its_python_twin_at_the_same_path():
    stems = {p.relative_to(SOURCES).with_suffix("").as_posix() for p in SOURCES.rglob("*")
             if p.suffix in (".hpp", ".cpp") and p.relative_to(SOURCES).parts[0] != "bindings"}
    assert stems, f"no C++ sources under {SOURCES}"
    orphans = sorted(s for s in stems - set(CPP_WITHOUT_TWIN) if not (PACKAGE / f"{s}.py").is_file())
    assert orphans == []
    assert set(CPP_WITHOUT_TWIN) <= stems


def test_each_stage_is_bound_by_its_own_function():
    stages = sorted({p.relative_to(SOURCES).parts[0] for p in SOURCES.rglob("*.?pp")} - {"bindings"})
    module = (SOURCES / "bindings" / "module.cpp").read_text()
    for stage in stages:
        assert (SOURCES / "bindings" / f"{stage}.cpp").is_file(), stage
        assert re.search(rf"\bbind_{stage}\(m\);", module), stage


def test_generator_never_imports_the_robot_and_the_robot_not_the_generator_at_import():
    assert "pdsc.model.robot" not in _graph()["pdsc.model.urdf_gen"]
    assert "pdsc.model.urdf_gen" not in _graph(top_level_only=True)["pdsc.model.robot"]
    code = ("import sys, pdsc.model.robot; assert 'pdsc.model.urdf_gen' not in sys.modules and 'yourdfpy' not in sys.modules; "
            "import pdsc.model.urdf_gen")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_layout_page_lists_every_module_and_nothing_else():
    # docs/layout.md: one line per module; a folder listed with none of its modules (the
    # command's, one per subcommand) stands for all of them.
    text = (PACKAGE.parent / "docs" / "layout.md").read_text()
    listed = set(re.findall(r"^(pdsc/\S*)", text, re.M))
    missing_paths = sorted(p for p in listed if not (PACKAGE.parent / p).exists())
    assert missing_paths == []
    whole = {p for p in listed if p.endswith("/") and not any(q != p and q.startswith(p) for q in listed)}
    unlisted = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).as_posix()
        folder = rel.rsplit("/", 1)[0] + "/"
        if path.name == "__init__.py":
            rel = folder
        if rel not in listed and not any(rel.startswith(w) for w in whole):
            unlisted.append(rel)
    assert unlisted == []
