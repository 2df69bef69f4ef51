"""The package layering: the engine stands alone; the components know nothing of the engine or of each other.

``sles_jax/declare.py`` is the vocabulary they share (fields, protocols, optional env hooks): it imports
nothing of the project, and it is the one module of ``sles_jax`` the components may import.
"""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("sles_jax", "algorithms", "envs_mjx", "sweeps", "benchmarks")


def imports_of(path: Path, package: str = "") -> set[str]:
    """Every module name a file imports, at any depth of the file; relative imports resolved against its
    ``package`` (by default the one its path under the repository names)."""
    if not package and path.resolve().is_relative_to(ROOT):
        parts = path.resolve().relative_to(ROOT).with_suffix("").parts
        package = ".".join(parts if parts[-1] == "__init__" else parts[:-1]).removesuffix(".__init__")
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")[:len(package.split(".")) - node.level + 1] if node.level else []
            module = ".".join([*base, *([node.module] if node.module else [])])
            if module:
                out.add(module)
                out |= {f"{module}.{a.name}" for a in node.names}
    return out


def offenders(package: str, forbidden: tuple[str, ...], allowed: tuple[str, ...] = ()) -> list[str]:
    """``package``'s imports of ``forbidden`` modules (or their submodules), except the ``allowed`` ones."""
    under = lambda name, prefixes: any(name == p or name.startswith(p + ".") for p in prefixes)
    paths = [ROOT / package] if package.endswith(".py") else sorted((ROOT / package).rglob("*.py"))
    bad = []
    for path in paths:
        for name in imports_of(path):
            if under(name, forbidden) and not under(name, allowed):
                bad.append(f"{path.relative_to(ROOT)} imports {name}")
    return bad


def test_the_engine_imports_neither_the_analyses_nor_the_robot_side():
    assert offenders("sles_jax/engine", ("sles_jax.thesis", "sles_jax.robot", "sles_jax.sweep", "sweeps")) == []


def test_components_import_only_the_shared_vocabulary_from_sles_jax():
    for package in ("algorithms", "envs_mjx"):
        assert offenders(package, ("sles_jax",), allowed=("sles_jax.declare",)) == []


def test_learners_and_environments_import_nothing_of_each_other():
    assert offenders("algorithms", ("envs_mjx",)) == []
    assert offenders("envs_mjx", ("algorithms",)) == []


def test_the_vocabulary_imports_nothing_of_the_project():
    assert offenders("sles_jax/declare.py", PROJECT) == []


def test_no_learner_module_imports_another():
    import algorithms

    learners = tuple(f"algorithms.{name}" for name in algorithms.LEARNERS)
    for name in algorithms.LEARNERS:
        others = tuple(m for m in learners if m != f"algorithms.{name}")
        assert offenders(f"algorithms/{name}.py", others) == [], name


def test_the_checker_sees_an_offending_import(tmp_path, monkeypatch):
    """The tests above can fail: an offending import is found at any depth of a file, in every spelling
    (``from algorithms import ddpg`` names ``algorithms.ddpg``; a relative one is resolved)."""
    package = tmp_path / "algorithms"
    package.mkdir()
    (package / "m.py").write_text("def f():\n    from sles_jax.thesis import figures\nfrom algorithms import ddpg\n"
                                  "from . import td3\nfrom .sac import make\nfrom ..envs_mjx import rover\n")
    found = imports_of(package / "m.py", package="algorithms")
    assert found >= {"sles_jax.thesis.figures", "algorithms.ddpg", "algorithms.td3", "algorithms.sac", "envs_mjx"}
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    assert offenders("algorithms", ("algorithms.ddpg",)) == ["algorithms/m.py imports algorithms.ddpg"]


def test_a_learner_module_loads_no_other_learner_and_no_environment():
    """At run time too: each learner imported afresh (the project's modules dropped from sys.modules between
    them) brings in no other learner and nothing of envs_mjx."""
    import json
    import subprocess
    import sys

    script = """
import importlib, json, sys
import algorithms
out = {}
for name in algorithms.LEARNERS:
    for m in [m for m in sys.modules if m.startswith(("algorithms.", "envs_mjx"))]:
        del sys.modules[m]
    importlib.import_module(f"algorithms.{name}")
    out[name] = sorted(m for m in sys.modules if m.startswith(("algorithms.", "envs_mjx")))
print(json.dumps(out))
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    import algorithms

    for name, loaded in json.loads(done.stdout.splitlines()[-1]).items():
        others = [m for m in loaded if m.split(".")[1] in algorithms.LEARNERS and m != f"algorithms.{name}"]
        assert others == [] and not any(m.startswith("envs_mjx") for m in loaded), (name, loaded)


def cycles(package: str) -> list[str]:
    """The modules of ``package`` (a folder under the repository) that reach themselves through imports among
    its own modules, at any depth of a file."""
    import pkgutil

    names = [f"{package}.{m.name}" for m in pkgutil.iter_modules([str(ROOT / package.replace(".", "/"))])]
    graph = {n: {i for i in imports_of(ROOT / (n.replace(".", "/") + ".py")) if i in names} for n in names}

    def reaches(a, b, seen=()):
        return any(c == b or (c not in seen and reaches(c, b, seen + (c,))) for c in graph[a])

    return [n for n in names if reaches(n, n)]


def test_the_analyses_import_no_module_that_imports_them_back():
    """No import cycle among the thesis's modules: the figures draw on the protocol, the OU study and the rover
    figures, and those on the plot helpers only."""
    assert cycles("sles_jax.thesis") == []


def test_the_engine_imports_no_module_that_imports_it_back():
    """No import cycle among the engine's modules (a function-level import counts): the loop's rooms
    (agent_state, acting, off_policy, on_policy, episodes) under train.py, the pipeline on the rooms."""
    assert cycles("sles_jax.engine") == []


def test_a_cycle_is_found(tmp_path, monkeypatch):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "a.py").write_text("def f():\n    from pkg import b\n")
    (package / "b.py").write_text("from pkg.a import f\n")
    (package / "c.py").write_text("import pkg.a\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    assert sorted(cycles("pkg")) == ["pkg.a", "pkg.b"]
