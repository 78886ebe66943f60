"""The import graph of the project's modules: no cycles, and the rooms of docs/architecture.md.

Every ``import`` / ``from ... import`` in a module counts, at module level or inside a function
(a deferred import hides a cycle from Python, not from a reader)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("envs", "collectors", "losses", "pipeline")


def _modules() -> dict[str, tuple[Path, bool]]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            found[name] = (path, path.name == "__init__.py")
    return found


def _imports(path: Path, name: str, is_package: bool) -> set[str]:
    base = name if is_package else name.rpartition(".")[0]
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:  # relative: from the package that holds this module
                parts = base.split(".")
                module = ".".join(parts[:len(parts) - node.level + 1] + ([module] if module else []))
            names |= {module} | {f"{module}.{a.name}" for a in node.names}
    return names


def graph() -> dict[str, set[str]]:
    """module -> the project modules it imports; an edge into a package's ``__init__`` is not
    followed (importing ``pipeline`` for its lazy API is not importing all of it)."""
    modules = _modules()
    packages = {m for m, (_, init) in modules.items() if init}
    return {m: {d for d in _imports(p, m, init) if d in modules and d != m and d not in packages}
            for m, (p, init) in modules.items()}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected group of more than one module (Tarjan), each as a closed path."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v), on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while (w := stack.pop()) != v:
                on.discard(w), group.append(w)
            on.discard(v)
            if group:
                out.append(_path(edges, sorted([v, *group])))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def _path(edges, group: list[str]) -> list[str]:
    """A shortest closed path through the group's first module (what to break)."""
    start, inside = group[0], set(group)
    paths, seen = [[start]], {start}
    while paths:
        path = paths.pop(0)
        for w in sorted(edges[path[-1]] & inside):
            if w == start:
                return path + [start]
            if w not in seen:
                seen.add(w), paths.append(path + [w])
    return group


def test_the_cycle_finder_names_a_cycle():
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(edges) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    found = cycles(graph())
    assert not found, "import cycles (a responsibility in the wrong room?):\n" + "\n".join(
        " -> ".join(c) for c in found)


def test_packages_import_only_those_above_them():
    allowed = {"envs": {"envs"}, "losses": {"losses", "envs"},
               "collectors": {"collectors", "envs", "losses"}, "pipeline": set(PACKAGES)}
    wrong = sorted(f"{m} imports {d}" for m, ds in graph().items() for d in ds
                   if d.split(".")[0] not in allowed[m.split(".")[0]])
    assert not wrong, wrong


def test_generic_modules_reach_a_world_only_through_the_worlds_table():
    wrong = sorted(f"{m} imports {d}" for m, ds in graph().items() for d in ds
                   if d.startswith("pipeline.worlds.") and d != "pipeline.worlds.hooks"
                   and not m.startswith("pipeline.worlds"))
    assert not wrong, wrong


#: pipeline's stages, each importing only those before it (docs/architecture.md).
STAGES = ("config", "build", "runs", "reporting", "eval", "interop", "loops", "studies")
#: What a world's package may import inside pipeline (and envs, losses, collectors): the
#: option tree, the atomic files and the stop flag, leaves of the import graph.
WORLD_MAY_IMPORT = ("pipeline.config.", "pipeline.runs.files", "pipeline.runs.stop",
                    "pipeline.worlds.")


def _stage(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "pipeline" and len(parts) > 2 else None


def test_pipeline_stages_import_only_the_stages_before_them():
    order = {stage: i for i, stage in enumerate(STAGES)}
    wrong = sorted(f"{m} imports {d}" for m, ds in graph().items() for d in ds
                   if _stage(m) in order and _stage(d) in order
                   and order[_stage(d)] > order[_stage(m)])
    assert not wrong, wrong


def test_a_worlds_package_imports_only_config_run_files_and_the_other_packages():
    wrong = sorted(f"{m} imports {d}" for m, ds in graph().items() for d in ds
                   if m.startswith("pipeline.worlds.") and m != "pipeline.worlds.hooks"
                   and d.startswith("pipeline.") and not d.startswith(WORLD_MAY_IMPORT))
    assert not wrong, wrong
