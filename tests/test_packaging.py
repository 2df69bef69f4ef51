"""What ``pip install .`` delivers: every third-party import declared, every file the code opens at run time in
the wheel, and the installed package working from a folder outside the checkout (issue 43)."""
import ast
import importlib
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sles_jax", "envs_mjx", "algorithms", "sweeps")
# import name -> distribution name, where they differ
DISTRIBUTIONS = {"orbax": "orbax-checkpoint", "mujoco_playground": "playground"}


def requirement_name(spec: str) -> str:
    """``"jax[cuda13]>=0.4"`` -> ``"jax"`` (PEP 508's name, normalised)."""
    name = spec.split(";")[0]
    for stop in "[<>=!~ ":
        name = name.split(stop)[0]
    return name.strip().lower().replace("_", "-")


def declared() -> tuple[set, set]:
    """The distributions ``pyproject.toml`` requires: ``(always, in some extra)``."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = {requirement_name(s) for specs in project["optional-dependencies"].values() for s in specs}
    return {requirement_name(s) for s in project["dependencies"]}, extras


def module_level(body) -> list:
    """The statements a module runs on import: its body, and the bodies of its top-level ``if``s and ``try``s."""
    out = []
    for node in body:
        out.append(node)
        if isinstance(node, (ast.If, ast.Try)):
            out += module_level(node.body + node.orelse + getattr(node, "finalbody", []) +
                                [s for h in getattr(node, "handlers", []) for s in h.body])
    return out


def imports() -> dict:
    """``{top-level module: [(file, line, at module level?)]}`` of every absolute import in the packages."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            top = {id(n) for n in module_level(tree.body)}
            for node in ast.walk(tree):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                         [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module else [])
                for name in names:
                    found.setdefault(name.split(".")[0], []).append(
                        (str(path.relative_to(ROOT)), node.lineno, id(node) in top))
    return found


def test_every_third_party_import_is_declared():
    """A module-level import is a dependency of every install; an import inside a function (an optional
    adapter: gymnax, Brax, Playground, TensorBoard) may come from an extra instead."""
    always, extras = declared()
    own = set(PACKAGES)
    missing = []
    for module, where in imports().items():
        if module in sys.stdlib_module_names or module in own or module == "__future__":
            continue
        dist = DISTRIBUTIONS.get(module, module).lower().replace("_", "-")
        needed_always = any(at_top for _, _, at_top in where)
        if dist not in always and (needed_always or dist not in extras):
            missing.append(f"{module} ({where[0][0]}:{where[0][1]}): not in "
                           f"{'dependencies' if needed_always else 'dependencies or an extra'}")
    assert not missing, "undeclared imports:\n" + "\n".join(missing)


def test_every_command_line_has_a_console_script():
    """Each ``python -m sles_jax.NAME`` command line (a module of ``sles_jax`` run as ``__main__``) is also the
    console script ``sles-NAME`` (underscores as dashes), whose entry point is that module's ``main``."""
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    commands = sorted(p.stem for p in (ROOT / "sles_jax").glob("*.py") if '__name__ == "__main__"' in p.read_text())
    assert sorted(scripts) == sorted("sles-" + c.replace("_", "-") for c in commands)
    for name, target in scripts.items():
        module, attr = target.split(":")
        assert module == "sles_jax." + name.removeprefix("sles-").replace("-", "_") and attr == "main", name
        assert callable(getattr(importlib.import_module(module), attr)), target


def test_the_scan_sees_an_undeclared_import(tmp_path, monkeypatch):
    """The scan can fail: a module importing an undeclared package is reported."""
    fake = tmp_path / "sles_jax"
    fake.mkdir()
    (fake / "m.py").write_text("import os\nimport not_a_dependency_of_ours\n\ndef f():\n    import gymnax\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGES", ("sles_jax",))
    (tmp_path / "pyproject.toml").write_text(
        '[project]\ndependencies = ["jax>=0.4"]\n[project.optional-dependencies]\ngymnax = ["gymnax"]\n')
    with pytest.raises(AssertionError, match="not_a_dependency_of_ours"):
        test_every_third_party_import_is_declared()
    (fake / "m.py").write_text("import jax\n\ndef f():\n    import gymnax\n")
    test_every_third_party_import_is_declared()


def data_files() -> list[Path]:
    """Every non-Python file inside the packages (the rover's MJCF models): what the code opens at run time."""
    return sorted(p.relative_to(ROOT) for package in PACKAGES for p in (ROOT / package).rglob("*")
                  if p.is_file() and p.suffix not in (".py", ".pyc"))


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The wheel ``pip install .`` builds in a fresh clone, unpacked into a folder of its own (its dependencies
    are this interpreter's).  Built from a copy without the checkout's build leftovers: an ``*.egg-info`` left by an
    earlier build lists the files it held, and setuptools would ship them whatever ``pyproject.toml`` says."""
    tmp = tmp_path_factory.mktemp("wheel")
    source = tmp / "source"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".git", ".venv", "*.egg-info", "build", "dist", "runs",
                                                                "__pycache__", ".pytest_cache", ".whl"))
    wheel = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "dist"), str(source)]
    built = subprocess.run(wheel[:4] + ["--no-build-isolation"] + wheel[4:], capture_output=True, text=True,
                           timeout=300)
    if built.returncode != 0:  # no setuptools or wheel here: pip builds it in isolation, from the package index
        built = subprocess.run(wheel, capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stderr
    wheel, = (tmp / "dist").glob("*.whl")
    site = tmp / "site"
    done = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-compile", "-q", "--target",
                           str(site), str(wheel)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return site


@pytest.mark.slow
def test_the_wheel_holds_every_data_file(installed):
    assert data_files(), "the scan found no data files (the rover's MJCF models are expected)"
    missing = [str(f) for f in data_files() if not (installed / f).is_file()]
    assert not missing, f"not in the wheel: {missing}"


def outside(installed: Path) -> dict:
    """The environment of a process that sees the installed wheel and not the checkout."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"PYTHONPATH": str(installed),
                                                                         "JAX_PLATFORMS": "cpu"}


MJX_ROVER = """
import jax, jax.numpy as jnp
import envs_mjx
from envs_mjx import rover
params = rover.default_params("real", "mjx")
state, obs = jax.jit(lambda pose: rover.reset_to(params, pose))(jnp.array([1.0, 1.0, 0.5]))
state, obs, _ = jax.jit(lambda s, a: rover.step(params, s, a, None))(state, jnp.zeros(2))
assert bool(jnp.all(jnp.isfinite(obs))) and float(jnp.abs(state.pose - jnp.array([1.0, 1.0, 0.5])).max()) < 0.05
print(envs_mjx.__file__)
"""


@pytest.mark.full
def test_the_installed_package_resets_and_steps_the_mjx_rover_from_another_folder(installed, tmp_path):
    """From a folder outside the checkout, with only the installed wheel on the path: the real rover's MJCF is
    read from the package, and the rover resets and takes a step (at rest) in MJX."""
    done = subprocess.run([sys.executable, "-c", MJX_ROVER], cwd=tmp_path, env=outside(installed),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert Path(done.stdout.strip().splitlines()[-1]).is_relative_to(installed), done.stdout


@pytest.mark.full
def test_the_installed_package_runs_the_mjx_rover_grid_from_another_folder(installed, tmp_path):
    """The same, through the command line: one chunk of ``rover_mjx`` at its smallest (about 100 s of MJX
    compiling on 2 cores)."""
    smallest = {"episodes": 1, "chunk_episodes": 1, "steps_per_episode": 8, "warmup_steps": 2, "batch_size": 8,
                "actors": 1, "updates_per_step": 1, "hidden": "8,8", "eval_every": 1, "eval_episodes": 1}
    run = subprocess.run([sys.executable, "-m", "sles_jax.sweep", "--grid", "rover_mjx", "--seeds", "1",
                          *(a for k, v in smallest.items() for a in ("--set", f"{k}={v}")), "--no-progress", "--out",
                          str(tmp_path / "run")], cwd=tmp_path, env=outside(installed), capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    assert (tmp_path / "run" / "summary.csv").is_file()
