"""The package mapping in pyproject.toml is complete, and the base install stays torch-free."""

import subprocess
import sys
import tomllib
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


def test_wheel_ships_the_firmware_codec_and_policies(tmp_path):
    """Package data outside the package folders' top level (comms/firmware, models/policies) is in the wheel."""
    import zipfile

    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(tmp_path), str(ROOT)], check=True, cwd=tmp_path)
    names = zipfile.ZipFile(next(tmp_path.glob("sharkswarm-*.whl"))).namelist()
    assert "sharkswarm/comms/firmware/rf_frame.c" in names
    assert "sharkswarm/comms/firmware/rf_vectors.json" in names
    assert not any(n.startswith(("models/", "runtime/", "sim/")) for n in names)
    shipped = sorted((ROOT / "models" / "policies").glob("*.onnx"))
    for graph in shipped:
        assert f"sharkswarm/models/policies/{graph.name}" in names


def test_no_import_cycles_between_packages():
    """Data flows one way: no cycle among the packages' module-level imports (TYPE_CHECKING ones aside)."""
    import re

    setup = _pyproject()["tool"]["setuptools"]
    folders = {name.split(".")[-1]: ROOT / path for name, path in setup["package-dir"].items() if "." in name}
    pattern = re.compile(r"^(?:from|import) (?:sharkswarm\.|\.\.)(\w+)", re.M)
    uses = {pkg: {m for f in folder.rglob("*.py") for m in pattern.findall(f.read_text())} & set(folders) - {pkg}
            for pkg, folder in folders.items()}
    seen = set()

    def visit(pkg, path):
        assert pkg not in path, f"import cycle: {' -> '.join(path + [pkg])}"
        if pkg not in seen:
            for dep in sorted(uses[pkg]):
                visit(dep, path + [pkg])
            seen.add(pkg)

    for pkg in sorted(folders):
        visit(pkg, [])
    assert not uses["sim"], "sim/ is the foundation and imports no other package"
