"""The package's shape: no import cycles, function-level imports only where they keep an
import light, every folder says what it is, and the public entry points still import.
Read from the source with `ast`, nothing imported."""

import ast
import functools
from pathlib import Path

import lerobot_phasecure

PACKAGE = Path(lerobot_phasecure.__file__).parent
NAME = "lerobot_phasecure"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in PACKAGE.rglob("*.py")}


def own_module(target: str) -> str | None:
    """The longest package module that a dotted import name names (None: not ours)."""
    while target and target not in MODULES:
        target = target.rpartition(".")[0]
    return target or None


@functools.cache
def imports(module: str) -> list[tuple[ast.stmt, bool, list[str]]]:
    """Every import statement of `module`: (node, inside a function, the dotted names it
    imports: `from a.b import c` names a.b and a.b.c, as c may be a module)."""
    found = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import):
                found.append((child, in_function, [a.name for a in child.names]))
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:  # relative: from the module's package
                    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
                    package = package.rsplit(".", child.level - 1)[0] if child.level > 1 else package
                    base = f"{package}.{base}" if base else package
                found.append((child, in_function, [base] + [f"{base}.{a.name}" for a in child.names]))
            visit(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    visit(ast.parse(MODULES[module].read_text()), False)
    return found


def import_graph() -> dict[str, set[str]]:
    """module -> the package modules it imports, at any level (a function-level import is
    still an edge: it hides a cycle, it does not remove it)."""
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for name in MODULES:
        for _, _, targets in imports(name):
            for target in filter(None, map(own_module, targets)):
                if target.startswith(NAME + ".") and target != name and not name.startswith(target + "."):
                    graph[name].add(target)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycles():
    cycle = find_cycle(import_graph())
    assert cycle is None, " -> ".join(cycle)


def test_the_engine_imports_nothing_above_it():
    graph = import_graph()
    for module, targets in graph.items():
        if module.startswith(f"{NAME}.engine"):
            above = sorted(t for t in targets if not t.startswith(f"{NAME}.engine"))
            assert not above, f"{module} imports {above}"


def test_every_folder_says_in_its_first_line_what_it_is():
    for init in PACKAGE.rglob("__init__.py"):
        doc = ast.get_docstring(ast.parse(init.read_text()))
        assert doc and doc.splitlines()[0].strip(), f"{init.relative_to(PACKAGE.parent)} has no docstring"


def test_curate_the_command_line_and_the_filter_share_one_set_of_defaults():
    import dataclasses
    import inspect

    from lerobot_phasecure import curate
    from lerobot_phasecure.cli.configs import DatasetSource
    from lerobot_phasecure.engine.settings import CurationSettings, ReadSettings
    from lerobot_phasecure.integration import filter as dataset_filter

    signature = inspect.signature(curate).parameters
    curation, reading = CurationSettings(), ReadSettings()
    for name in ("strategy", "aggregate", "keep_fraction", "selection", "threshold", "phase_metrics"):
        assert signature[name].default == getattr(curation, name), name
    for name in ReadSettings.__dataclass_fields__:
        assert signature[name].default == getattr(reading, name), name
        assert getattr(DatasetSource(), name) == getattr(reading, name), name
    # curate's metric=None means the default metric for global and uniform.
    assert signature["metric"].default is None and curation.metric == "gripper_timing"
    dataset_filter.install()
    fields = {f.name: f.default for f in dataclasses.fields(dataset_filter.FilteredDatasetConfig)}
    assert fields["filter_keep"] == curation.keep_fraction and fields["filter_aggregate"] == curation.aggregate
    for name in ("state_key", "action_key", "phase_key", "gripper_channel", "truncate"):
        assert fields[f"filter_{name}"] == getattr(reading, name), name


# --- function-level imports ---------------------------------------------------------------
# A function may import a module of these packages where its own module has not already
# imported that module at the top: heavy to import (torch and LeRobot take seconds, the
# others tenths) or optional extras (ray, LIBERO and its simulator). numpy is one because
# `import lerobot_phasecure` and `phasecure --help` import none of these.
HEAVY = {
    "torch", "lerobot", "libero", "robosuite", "mujoco", "numba", "ray", "sklearn", "scipy",
    "matplotlib", "datasets", "pyarrow", "pandas", "draccus", "numpy",
}  # fmt: skip

# An own module may be imported lazily where it (with what it imports at its top) brings
# in a heavy module that the importing module does not. Every other function-level import
# is listed here, (module, imported module) -> why it stays in its function.
LAZY_IMPORTS: dict[tuple[str, str], str] = {}


@functools.cache
def top_level_imports(module: str) -> frozenset[str]:
    """The third-party modules that importing `module` imports through this package: its
    own top-level imports, its packages' and those of the package modules they import."""
    found: set[str] = set()
    todo, seen = [module], set()
    while todo:
        current = todo.pop()
        if current in seen:
            continue
        seen.add(current)
        parts = current.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]
        for _, in_function, targets in imports(current):
            if in_function:
                continue
            ours = {own_module(t) for t in targets} - {None}
            if ours:
                todo += ours
            else:
                found.update(targets)
    return frozenset(found)


def heavy(modules: set[str]) -> set[str]:
    return {m for m in modules if m.split(".")[0] in HEAVY}


def function_level_imports() -> list[tuple[str, str, list[str], int]]:
    """(module, imported module, the dotted names, line) of every import inside a function."""
    out = []
    for module in sorted(MODULES):
        for node, in_function, targets in imports(module):
            if in_function:
                out.append((module, targets[0], targets, node.lineno))
    return out


def unjustified_lazy_imports() -> list[str]:
    """The function-level imports that bring in no heavy module and are not listed."""
    wrong = []
    for module, imported, targets, line in function_level_imports():
        if (module, imported) in LAZY_IMPORTS:
            continue
        already = heavy(top_level_imports(module))
        ours = {own_module(t) for t in targets} - {None}
        if ours:
            brings = set().union(*(heavy(top_level_imports(t)) for t in ours)) - already
        else:
            brings = heavy(set(targets)) - already
        if not brings:
            wrong.append(f"{module}:{line} imports {imported} inside a function")
    return wrong


def test_function_level_imports_are_of_heavy_or_optional_modules_or_listed_with_a_reason():
    wrong = unjustified_lazy_imports()
    assert not wrong, (
        "Move these imports to the module top, or add them to LAZY_IMPORTS with the reason:\n" + "\n".join(wrong)
    )


def test_every_listed_lazy_import_still_exists():
    found = {(module, imported) for module, imported, _, _ in function_level_imports()}
    assert not set(LAZY_IMPORTS) - found, sorted(set(LAZY_IMPORTS) - found)
