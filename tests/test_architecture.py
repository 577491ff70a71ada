"""The package's shape: no import cycles, every folder says what it is, and the public
entry points still import. Read from the source with `ast`, nothing imported."""

import ast
from pathlib import Path

import lerobot_phasecure

PACKAGE = Path(lerobot_phasecure.__file__).parent
NAME = "lerobot_phasecure"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """module -> the package modules it imports, at any level (a function-level import is
    still an edge: it hides a cycle, it does not remove it)."""
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for target in targets:
                # the longest package module that the import names
                while target and target not in modules:
                    target = target.rpartition(".")[0]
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
