"""The package's shape: no import circle among mindmap/ modules, and no stage imports another stage."""
import ast
import collections
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "mindmap"


def import_graph() -> dict[str, set[str]]:
    """module -> the mindmap modules it imports (anywhere in it), without a submodule's edge to its own package
    (which Python loads first, so it is no circle)."""
    modules = {("mindmap." + ".".join(p.relative_to(PACKAGE).with_suffix("").parts)).removesuffix(".__init__"): p
               for p in PACKAGE.rglob("*.py")}
    graph = collections.defaultdict(set)
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")
                    base = ".".join(parts[:len(parts) - node.level + 1] + ([node.module] if node.module else []))
                targets = [base] + [f"{base}.{alias.name}" for alias in node.names]
            elif isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                continue
            graph[name] |= {t for t in targets if t in modules and t != name and not name.startswith(t + ".")}
    return graph


def test_no_import_circle():
    graph, state, circles = import_graph(), {}, []

    def visit(module, path):
        state[module] = "open"
        for target in sorted(graph[module]):
            if state.get(target) == "open":
                circles.append(path[path.index(target):] + [target] if target in path else [module, target])
            elif target not in state:
                visit(target, path + [target])
        state[module] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert circles == []


def test_stages_do_not_import_each_other():
    graph = import_graph()
    stages = [m for m in graph if m.startswith("mindmap.stages.")]
    assert stages  # demos, dataset, train, evaluate
    assert {m: sorted(t for t in graph[m] if t.startswith("mindmap.stages")) for m in stages} == {m: [] for m in stages}
