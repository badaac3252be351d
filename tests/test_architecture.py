"""The packages' import direction: a lower layer never imports a higher one (docs/conventions.md, "Layers").

Every module's imports are read with `ast`: function-level and type-only (`if TYPE_CHECKING:`) imports count
too, so a dependency cannot hide in a type hint (vision names what it needs of a calibration as a protocol).
"""

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Lowest first. `sharkswarm` is the core (fields, version, cli) that every package builds on; `experiments`
# (the paper's comparisons) sits on top: nothing imports it (shark-policy finds its command by entry point).
LAYERS = ["sharkswarm", "sim", "models", "vision", "calibration", "comms", "hil", "runtime", "experiments"]


def _folders() -> dict[str, Path]:
    dirs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    return {name.rpartition(".")[2]: ROOT / folder for name, folder in dirs.items()}


def imported_packages(path: Path, package: str, source: str | None = None) -> set[str]:
    """The sharkswarm packages a module of `package` imports (absolute or relative); `source`: its text if not
    the file's."""
    tree = ast.parse(path.read_text() if source is None else source, str(path))
    depth = len(path.relative_to(_folders()[package]).parts)  # 1: a module at the package's top level
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.ImportFrom) and package != "sharkswarm" and node.level == depth + 1:
            names = [f"sharkswarm.{node.module or alias.name}" for alias in node.names]  # from .. import x
        else:
            continue  # within the package
        for name in names:
            head, _, rest = name.partition(".")
            if head == "sharkswarm":
                sub = rest.partition(".")[0]
                found.add(sub if sub in LAYERS else "sharkswarm")
    return found - {package}


def test_every_package_has_a_layer():
    assert set(_folders()) == set(LAYERS)


def test_no_package_imports_a_higher_layer():
    upward = []
    for package, folder in _folders().items():
        files = folder.glob("*.py") if package == "sharkswarm" else folder.rglob("*.py")
        for path in files:
            for used in imported_packages(path, package):
                if LAYERS.index(used) > LAYERS.index(package):
                    upward.append(f"{path.relative_to(ROOT)} ({package}) imports {used}")
    assert upward == []


# runtime's sub-packages in the order of the flow (runtime/__init__.py): each imports only earlier ones.
RUNTIME_ORDER = ["config", "nodes", "record", "run", "shell"]


def _runtime_part(name: str) -> str | None:
    """The runtime sub-package (or config) of an absolute module name, None outside runtime."""
    parts = name.split(".")
    return parts[2] if parts[:2] == ["sharkswarm", "runtime"] and len(parts) > 2 else None


def test_runtime_subpackages_import_only_earlier_ones():
    import importlib.util

    backward = []
    for path in (ROOT / "runtime").rglob("*.py"):
        rel = path.relative_to(ROOT / "runtime").with_suffix("").parts
        if rel[-1] == "__init__":
            rel = rel[:-1]
        module = ".".join(("sharkswarm", "runtime", *rel))
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        here = _runtime_part(module)
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                base = importlib.util.resolve_name("." * node.level + (node.module or ""), package) \
                    if node.level else node.module
                names = [base] if node.module else [f"{base}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                used = _runtime_part(name)
                if here in RUNTIME_ORDER and used in RUNTIME_ORDER and \
                        RUNTIME_ORDER.index(used) > RUNTIME_ORDER.index(here):
                    backward.append(f"runtime/{'/'.join(rel)}.py ({here}) imports {name}")
    assert backward == []


def test_the_check_sees_relative_absolute_and_type_only_imports():
    module = ROOT / "calibration" / "pool.py"
    assert "vision" in imported_packages(module, "calibration")
    type_only = "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from sharkswarm.calibration import Calibration\n"
    assert imported_packages(ROOT / "vision" / "tracker.py", "vision", type_only) == {"calibration"}
    assert "sim" in imported_packages(ROOT / "models" / "cli.py", "models")  # from ..sim.evaders import …
    assert "comms" in imported_packages(ROOT / "runtime" / "run" / "session.py", "runtime")
    assert "sim" in imported_packages(ROOT / "hil" / "firmware.py", "hil")
