"""The package layering: the engine stands alone; components know nothing of the engine."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def imports_of(path: Path) -> set[str]:
    """Every module name a file imports (absolute), at any depth of the file."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def offenders(package: str, forbidden: tuple[str, ...]) -> list[str]:
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for name in imports_of(path):
            if any(name == f or name.startswith(f + ".") for f in forbidden):
                bad.append(f"{path.relative_to(ROOT)} imports {name}")
    return bad


def test_the_engine_imports_neither_the_analyses_nor_the_robot_side():
    assert offenders("sles_jax/engine", ("sles_jax.thesis", "sles_jax.robot", "sles_jax.sweep", "sweeps")) == []


def test_components_import_nothing_from_sles_jax():
    assert offenders("algorithms", ("sles_jax",)) == []
    assert offenders("envs_mjx", ("sles_jax",)) == []


def test_the_checker_sees_an_offending_import(tmp_path):
    """The test above can fail: an engine-style file importing the analyses is found, at any depth."""
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "m.py").write_text("def f():\n    from sles_jax.thesis import figures\n")
    assert imports_of(package / "m.py") >= {"sles_jax.thesis", "sles_jax.thesis.figures"}
