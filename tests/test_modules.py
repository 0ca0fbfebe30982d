"""The package's shape: no two modules import each other, directly or through others (lazy
imports inside functions count too; a module's `if __name__ == "__main__":` block does not,
since it runs as __main__); and the documentation rules (README length, deviations complete)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _modules() -> dict[str, Path]:
    out = {}
    for f in sorted((ROOT / "mavca").rglob("*.py")):
        parts = f.relative_to(ROOT).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def _is_main_block(node: ast.AST) -> bool:
    test = getattr(node, "test", None)
    return (
        isinstance(node, ast.If)
        and isinstance(test, ast.Compare)
        and isinstance(test.left, ast.Name)
        and test.left.id == "__name__"
    )


def _imports(tree: ast.AST, modules: dict[str, Path]) -> set[str]:
    """The package's modules that `tree` imports (`from pkg import sub` counts as sub)."""
    found: set[str] = set()
    stack = [tree]
    while stack:
        node = stack.pop()
        if _is_main_block(node):
            continue
        if isinstance(node, ast.ImportFrom) and node.module:
            subs = {f"{node.module}.{a.name}" for a in node.names} & set(modules)
            found |= subs or ({node.module} & set(modules))
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names} & set(modules)
        stack.extend(ast.iter_child_nodes(node))
    return found


def import_graph() -> dict[str, set[str]]:
    modules = _modules()
    graph = {}
    for name, path in modules.items():
        graph[name] = _imports(ast.parse(path.read_text()), modules) - {name, "mavca"}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_the_checker_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_module_imports_itself_through_others():
    graph = import_graph()
    assert "mavca.train" in graph and "mavca.imitation" in graph["mavca.train"]
    assert cycles(graph) == []


def test_train_stays_a_short_module():
    assert len((ROOT / "mavca" / "train.py").read_text().splitlines()) <= 600


def _reconstructed_constants() -> list[str]:
    """The names paper.py defines in its block of reconstructed [R] values."""
    text = (ROOT / "mavca" / "paper.py").read_text()
    block = text.split("# --- Reconstructed [R]", 1)[1]
    tree = ast.parse(block.split("\n", 1)[1])
    return [t.id for node in tree.body if isinstance(node, ast.Assign) for t in node.targets]


def test_every_reconstructed_constant_has_its_reason_in_the_deviations_page():
    names = _reconstructed_constants()
    page = (ROOT / "docs" / "deviations.md").read_text()
    assert "MAV_RADIUS" in names and len(names) > 20
    assert [n for n in names if n not in page] == []


def test_the_readme_is_a_manual_with_its_two_commands_first():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 300
    assert lines[3].startswith("./reproduce.sh          #")
    assert lines[4].startswith("./reproduce.sh test     #")
    assert "## Results" in lines
