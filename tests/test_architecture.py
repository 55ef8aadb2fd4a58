"""The house's floors (docs/architecture.md): no import cycle among snapopt's modules, counting
imports inside functions too, and no module below the command line imports argparse."""
import ast
from pathlib import Path

SRC = Path(__file__).parents[1] / "src" / "snapopt"


def _modules() -> dict:
    out = {}
    for f in SRC.rglob("*.py"):
        parts = f.relative_to(SRC.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = f
    return out


def _imports(mods: dict) -> dict:
    """module -> the snapopt modules it imports (the package root's lazy exports left out)."""
    edges = {m: set() for m in mods}
    for m, f in mods.items():
        package = m.split(".") if f.name == "__init__.py" else m.split(".")[:-1]
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = ".".join(package[:len(package) - node.level + 1] + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                for cand in [base] + [f"{base}.{a.name}" for a in node.names]:
                    if cand in mods and cand not in (m, "snapopt"):
                        edges[m].add(cand)
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in mods and a.name not in (m, "snapopt"):
                        edges[m].add(a.name)
    return edges


def test_the_import_scan_sees_imports():
    edges = _imports(_modules())
    assert "snapopt.physics" in edges["snapopt.evaluate"]          # module level
    assert "snapopt.solvers.iterative" in edges["snapopt.solvers.nlp"]   # inside a function


def test_no_import_cycle():
    edges = _imports(_modules())
    state = {}

    def visit(m, path):
        state[m] = "open"
        for n in sorted(edges[m]):
            if state.get(n) == "open":
                raise AssertionError("import cycle: " + " -> ".join(path[path.index(n):] + [n]))
            if n not in state:
                visit(n, path + [n])
        state[m] = "done"

    for m in sorted(edges):
        if m not in state:
            visit(m, [m])


def test_argparse_only_in_the_command_line():
    users = [f.name for f in SRC.rglob("*.py") if "argparse" in f.read_text(encoding="utf-8")
             and f.name not in ("cli.py",)]
    assert users == []
