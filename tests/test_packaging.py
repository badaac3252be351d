"""The package mapping in pyproject.toml is complete, and the base install stays torch-free."""

import subprocess
import sys
import tomllib

import pytest
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _pyproject():
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_every_package_folder_is_listed():
    setup = _pyproject()["tool"]["setuptools"]
    listed = set(setup["packages"])
    found = set()
    for name, folder in setup["package-dir"].items():
        base = ROOT / folder
        assert (base / "__init__.py").is_file(), f"{folder}/ has no __init__.py"
        for init in base.rglob("__init__.py"):
            rel = init.parent.relative_to(base)
            found.add(".".join([name, *rel.parts]) if rel.parts else name)
    assert found == listed, f"unlisted: {sorted(found - listed)}, listed but missing: {sorted(listed - found)}"
    assert all(p == "sharkswarm" or p.startswith("sharkswarm.") for p in listed)


def test_installed_subpackages_come_from_the_top_level_folders():
    import sharkswarm.models
    import sharkswarm.sim

    assert Path(sharkswarm.sim.__file__).parent == ROOT / "sim"
    assert Path(sharkswarm.models.__file__).parent == ROOT / "models"


def test_torch_only_in_the_train_extra():
    project = _pyproject()["project"]
    assert not any(dep.startswith("torch") for dep in project["dependencies"])
    torch_pin = [d for d in project["optional-dependencies"]["train"] if d.startswith("torch")]
    assert torch_pin == ["torch>=2.4,<2.14"]


def test_simulation_and_evaluation_import_without_torch():
    code = ("import sys, sharkswarm.sim.world, sharkswarm.sim.env, sharkswarm.models.evaluate, "
            "sharkswarm.models.cli; assert 'torch' not in sys.modules, 'torch was imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def _quick_start_lines():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return [block.strip() for block in section.split("```")[1::2]]


def test_readme_has_two_quick_start_commands_and_ci_runs_the_second():
    lines = _quick_start_lines()
    assert len(lines) == 2 and all("\n" not in line for line in lines)
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert lines[1] in ci, ".ci/run must run the README's test command"


@pytest.fixture(scope="module")
def wheel_names(tmp_path_factory) -> dict[str, bytes]:
    """The files of the wheel built from this checkout, by name."""
    import zipfile

    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(out), str(ROOT)], check=True, cwd=out)
    wheel = zipfile.ZipFile(next(out.glob("sharkswarm-*.whl")))
    return {name: wheel.read(name) for name in wheel.namelist()}


def test_wheel_ships_the_firmware_codec_and_policies(wheel_names):
    """Package data outside the package folders' top level (comms/firmware, models/policies) is in the wheel."""
    names = list(wheel_names)
    assert "sharkswarm/comms/firmware/rf_frame.c" in names
    assert "sharkswarm/comms/firmware/rf_vectors.json" in names
    assert not any(n.startswith(("models/", "runtime/", "sim/", "hil/", "benchmarks/", "tools/")) for n in names)
    shipped = sorted((ROOT / "models" / "policies").glob("*.onnx"))
    for graph in shipped:
        assert f"sharkswarm/models/policies/{graph.name}" in names


def test_no_file_of_the_wheel_runs_git(wheel_names):
    """Scripts that read git history (benchmarks against a revision) live in benchmarks/, outside the wheel.
    The one git call in the package, sharkswarm/version.py's `git describe`, runs only from a source checkout
    (an editable install); installed from the wheel it returns the package version without running git."""
    import re

    git = re.compile(rb"""["'\[]\s*["']?git["'],|\bgit (show|worktree|log|diff|checkout)\b""")
    runs_git = sorted(name for name, data in wheel_names.items()
                      if name.endswith(".py") and git.search(data) and name != "sharkswarm/version.py")
    assert runs_git == []
    site = subprocess.run([sys.executable, "-c", "import sharkswarm.version as v; print(v.CHECKOUT)"],
                          capture_output=True, text=True, check=True).stdout.strip()
    assert Path(site) == ROOT  # this test runs from the checkout: version.py's guard looks for ROOT/pyproject.toml


# Where each third-party import belongs: its distribution and the install that provides it.
MODULE_DISTRIBUTION = {
    "numpy": "numpy", "onnxruntime": "onnxruntime", "cv2": "opencv-python-headless", "zenoh": "eclipse-zenoh",
    "filterpy": "filterpy", "serial": "pyserial", "mcap": "mcap", "matplotlib": "matplotlib", "tomli_w": "tomli-w",
    "foxglove": "foxglove-sdk", "pettingzoo": "pettingzoo", "gymnasium": "gymnasium", "torch": "torch",
    "onnx": "onnx", "tqdm": "tqdm", "websockets": "websockets", "click": "click", "benchmarl": "benchmarl",
    "torchrl": "torchrl", "tensordict": "tensordict", "ray": "ray", "mpe2": "mpe2",
}
# The files that may import an extra's modules (everything else runs on the base install).
EXTRA_USERS = {
    "env": {"sim/env.py"},
    "train": {"models/magrpo.py", "models/mamba2.py", "models/policy.py", "models/export.py", "models/cli.py",
              "models/ddpg_evader.py", "experiments/happo.py", "experiments/cells.py", "experiments/baselines.py",
              "experiments/pool_env.py"},
    "experiments": {"experiments/happo.py", "experiments/baselines.py", "experiments/suite.py",
                    "experiments/pool_env.py"},
}


def _distribution(requirement: str) -> str:
    import re

    return re.split(r"[<>=!~\[ ;]", requirement, maxsplit=1)[0].lower()


def _third_party_imports() -> dict[str, set[str]]:
    """file (relative to the root) → top-level modules it imports (lazily too) that are neither stdlib nor ours."""
    import ast

    setup = _pyproject()["tool"]["setuptools"]
    found = {}
    for folder in set(setup["package-dir"].values()):
        for path in (ROOT / folder).rglob("*.py"):
            imported = set()
            for node in ast.walk(ast.parse(path.read_text(), str(path))):  # import statements, not text that reads like one
                if isinstance(node, ast.Import):
                    imported.update(alias.name.split(".")[0] for alias in node.names)
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    imported.add(node.module.split(".")[0])
            modules = imported - set(sys.stdlib_module_names) - {"sharkswarm"}
            if modules:
                found[str(path.relative_to(ROOT))] = modules
    return found


def test_every_import_is_declared_in_the_install_that_runs_it():
    """Each package file's third-party imports come from the base dependencies, or from the extra it is listed
    under; and every base dependency is imported by some file (no unused ones)."""
    project = _pyproject()["project"]
    base = {_distribution(d) for d in project["dependencies"]}
    extras = {name: {_distribution(d) for d in deps} for name, deps in project["optional-dependencies"].items()}
    used = set()
    for file, modules in sorted(_third_party_imports().items()):
        allowed = base.union(*(extras[e] for e, files in EXTRA_USERS.items() if file in files))
        for module in modules:
            assert module in MODULE_DISTRIBUTION, f"{file} imports {module}: declare its distribution"
            dist = MODULE_DISTRIBUTION[module]
            assert dist in allowed, f"{file} imports {module} ({dist}), which its install does not provide"
            used.add(dist)
    assert base <= used, f"base dependencies nothing imports: {sorted(base - used)}"
    for requirement in project["dependencies"] + [d for deps in project["optional-dependencies"].values()
                                                  for d in deps if not d.startswith("sharkswarm")]:
        assert ">=" in requirement and "<" in requirement, f"{requirement}: give a tested floor and an upper bound"


MIN_VERSIONS = ROOT / "tests" / "min-versions.txt"


def test_floors_are_the_tested_minimum_versions():
    """Every floor of the base, env and dev installs is the version tests/min-versions.txt pins (and was tested);
    the train extra's floors (torch, onnx, tqdm) are not tested at their floor."""
    from packaging.version import Version

    project = _pyproject()["project"]
    pinned = dict(line.split("==") for line in MIN_VERSIONS.read_text().splitlines() if "==" in line)
    extras = project["optional-dependencies"]
    for requirement in project["dependencies"] + extras["env"] + [d for d in extras["dev"] if "[" not in d]:
        name, floor = _distribution(requirement), requirement.split(">=")[1].split(",")[0]
        assert name in pinned, f"{name} has no tested minimum version in {MIN_VERSIONS.name}"
        assert Version(pinned[name]) == Version(floor), f"{requirement}: the tested floor is {pinned[name]}"


@pytest.mark.slow
@pytest.mark.parametrize("versions", ["newest", "floors"])
def test_the_base_install_runs_the_mock_pool_without_torch(tmp_path, versions):
    """`pip install .` into a fresh venv without system site-packages (the newest versions the bounds allow,
    or the floors): no torch, no RL or training extras, and `shark-runtime run --mock` runs and records
    the Foxglove channels."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    assert "include-system-site-packages = false" in (venv / "pyvenv.cfg").read_text()
    python = venv / "bin" / "python"
    constraints = ["-c", str(MIN_VERSIONS)] if versions == "floors" else []
    subprocess.run([python, "-m", "pip", "install", "-q", *constraints, str(ROOT)], check=True, cwd=tmp_path)
    for module in ("torch", "onnx", "tqdm", "pettingzoo", "gymnasium"):
        probe = subprocess.run([python, "-c", f"import {module}"], capture_output=True, cwd=tmp_path)
        assert probe.returncode != 0, f"{module} is importable from the base install"
    out = tmp_path / "run"
    run = subprocess.run([venv / "bin" / "shark-runtime", "run", "--mock", "--episodes", "1", "--out", str(out)],
                         capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert run.returncode == 0 and "success:" in run.stdout, run.stdout + run.stderr
    topics = subprocess.run([python, "-c", "import sys; from mcap.reader import make_reader; "
                             "print(sorted({c.topic for _, c, _ in make_reader(open(sys.argv[1], 'rb')).iter_messages()}))",
                             str(out / "bus.mcap")], capture_output=True, text=True, check=True).stdout
    assert "/scene" in topics and "/camera/image" in topics, topics
