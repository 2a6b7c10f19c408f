"""The robot's code loads neither the simulator nor plotting; the core imports nothing else."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "oisac"
UPPER = ("oisac.sim", "oisac.experiments", "oisac.ros", "oisac.cli")


@pytest.mark.parametrize("module", ["oisac", "oisac.control.follower", "oisac.link.receiver"])
def test_the_robots_code_does_not_load_the_simulator_or_matplotlib(module):
    code = (
        f"import sys, {module}\n"
        "UP = ('oisac.sim', 'oisac.experiments', 'matplotlib')\n"
        "bad = sorted(m for m in sys.modules if m.startswith(UP))\n"
        "print(','.join(bad))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == ""


def test_the_simulator_camera_is_still_reachable_from_the_package():
    import oisac

    assert oisac.CameraModel.__module__ == "oisac.sim.camera_model"
    with pytest.raises(AttributeError):
        _ = oisac.NoSuchThing  # type: ignore[attr-defined]


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return names


def test_the_core_imports_nothing_else_in_oisac():
    for path in (SRC / "core").glob("*.py"):
        inside = {m for m in _imports(path) if m.startswith("oisac")}
        assert inside <= {"oisac.errors"}, (path.name, inside)


@pytest.mark.parametrize("layer", ["control", "estimation", "sensing", "link"])
def test_lower_layers_do_not_import_the_simulator(layer):
    for path in (SRC / layer).glob("*.py"):
        upward = {
            m
            for m in _imports(path)
            if m.startswith(("oisac.sim", "oisac.experiments", "oisac.ros", "oisac.cli"))
        }
        assert not upward, (f"{layer}/{path.name}", upward)


# the layers from the bottom up; a module may import its own layer and those below it
LAYERS = ("core", "link", "sensing", "estimation", "control", "sim", "logs", "experiments", "ros", "cli")


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if len(parts) < 2 or parts[0] != "oisac":
        return None
    return LAYERS.index(parts[1]) if parts[1] in LAYERS else None


@pytest.mark.parametrize("layer", LAYERS)
def test_no_layer_imports_one_above_it(layer):
    level = LAYERS.index(layer)
    for path in (SRC / layer).rglob("*.py"):
        above = {m for m in _imports(path) if (_layer(m) or 0) > level}
        assert not above, (f"{layer}/{path.relative_to(SRC / layer)}", above)
