"""handeye_core is layered: a module imports only from its own layer or the layers below it.

The table below is the architecture (docs/architecture.md explains it). Every module of the
package, controllers/, presets/ and session/ included, is parsed (ast) and every import of
handeye_core it makes is checked, lazy ones inside functions too, so no import circle can form:
a module never reaches up, and within one layer the imports must form no cycle either.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parent.parent / "handeye_core"

#: Lowest first. A module may import from its own layer or from a layer listed before it.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "lawkit", "laws", "scenario_kinds", "status", "rotations", "live_metrics",
     "optimisers", "section", "camera_params"),  # pure leaves: nothing of handeye_core above
    # them; section is the base of the preset models, camera_params the camera's (below the laws:
    # the calibrated IBVS holds a camera), lawkit what a law is made of, laws the table of every
    # law (laws/<kind>.py, each a law with everything of its own: pure at import, compiled by
    # controllers/); scenario_kinds the table of scenario facts, status the run status
    ("params", "params_meta", "files", "limits"),  # the schema (every parameter once; [meta] and
    # [expect] in params_meta); atomic writes, the bounded reader, the checked writer; job size
    # limits (counts only)
    ("camera", "arm", "imaging", "ur5_mjcf"),  # geometry; image mode's render and detect
    # (OpenCV); the UR5's MuJoCo model, generated from arm.py's DH table
    ("trace", "metrics"),  # the record of a run and what is measured from it
    ("presets",),  # TOML presets: no compiled code (laws facts come from laws.py)
    ("jit", "command", "events", "raster", "controllers", "frame", "kernel", "interpret"),  # numba
    # starts here; the loop's command limits (command), image mode's compiled render and detect
    # (raster), the frame after the measurement (frame); the kernel's interpreted twin (the same
    # source, run without compiling)
    ("noise", "scenarios", "frame_loop", "mujoco_plant", "mujoco_loop", "members", "law_table"),
    # packing presets into the kernel's arrays; image mode's frame loop over the same arrays;
    # MuJoCo's dynamic arm and rendered camera, and their frame loop; the gains a law reads
    ("sim", "plant", "batch", "execution", "controller", "export"),  # drivers: one run, a batch,
    # chunks for executors, a law stepped in the user's own loop and written as C
    ("expect", "session", "sweep", "poses"),  # jobs, each with its own check
    ("tune", "study", "margins", "frequency", "certificate"),  # jobs built on a sweep; margins:
    # k-sections of batches; frequency: the Bode sweep, and the LADRC's analytic loop in
    # python-control; certificate: the ADRC's sector LMI (cvxpy, SCS) beside the margins
    ("robust",),  # a tune over the study's poses
)
LAYER_OF = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def _unit(path: Path) -> str:
    """The layer unit of a module file: its top-level module or package under handeye_core."""
    return path.relative_to(CORE).parts[0].removesuffix(".py")


def _modules() -> list[Path]:
    return sorted(p for p in CORE.rglob("*.py") if "__pycache__" not in p.parts)


def _module_name(path: Path) -> list[str]:
    parts = list(path.relative_to(CORE).with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def core_imports(path: Path) -> set[str]:
    """The handeye_core units ``path`` imports anywhere in its code (top level or lazily)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name[:-1]  # what "." means here
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "handeye_core" and len(parts) > 1:
                    found.add(parts[1])
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                parts = (node.module or "").split(".")
                if parts[0] != "handeye_core":
                    continue
                target = parts[1:]
            else:
                base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
                target = base + (node.module.split(".") if node.module else [])
            if target:
                found.add(target[0])
            else:  # "from .. import kernel": the names are the modules
                found |= {alias.name for alias in node.names}
    return found


def test_every_module_has_a_layer():
    units = {_unit(p) for p in _modules()} - {"__init__"}
    assert units <= set(LAYER_OF), f"add these to LAYERS: {sorted(units - set(LAYER_OF))}"
    assert set(LAYER_OF) <= units, f"LAYERS names missing modules: {sorted(set(LAYER_OF) - units)}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(CORE)))
def test_module_imports_only_its_layer_or_below(path):
    unit = _unit(path)
    if unit == "__init__":
        return
    up = {other for other in core_imports(path) - {unit}
          if LAYER_OF.get(other, len(LAYERS)) > LAYER_OF[unit]}
    assert not up, (f"{path.relative_to(CORE)} (layer {LAYER_OF[unit]}) imports from a higher "
                    f"layer: {sorted(up)}")


def test_no_import_cycle_between_units():
    """Within a layer imports may go sideways; together they must still form no cycle."""
    graph: dict[str, set[str]] = {u: set() for u in LAYER_OF}
    for path in _modules():
        unit = _unit(path)
        if unit != "__init__":
            graph[unit] |= core_imports(path) - {unit}
    state: dict[str, int] = {}

    def visit(node: str, trail: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycle = trail[trail.index(nxt):] + [nxt] if nxt in trail else [node, nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt, trail + [nxt])
        state[node] = 2

    for unit in graph:
        if unit not in state:
            visit(unit, [unit])


def test_the_layer_check_sees_lazy_and_relative_imports():
    """The parser is what the layer rule rests on: it must see an import inside a function and
    every spelling of a relative import (so the test above cannot pass by not looking)."""
    assert {"params", "jit", "camera"} <= core_imports(CORE / "controllers" / "__init__.py")
    code = ("def f():\n    from ..kernel import advance\n    from .. import sim\n"
            "    import handeye_core.study\n    from .codec import loads\n")
    assert _imports_as(code, CORE / "presets" / "probe.py") == {"kernel", "sim", "study",
                                                                  "presets"}
    assert _imports_as("from .controllers.adrc import LAW\n", CORE / "tune.py") == {"controllers"}


def _imports_as(code: str, where: Path) -> set[str]:
    """core_imports of ``code`` as if it were the file ``where`` (which need not exist)."""
    import unittest.mock

    with unittest.mock.patch.object(Path, "read_text", lambda self, encoding=None: code):
        return core_imports(where)


def test_presets_load_without_numba():
    """Loading a TOML preset imports no compiled code (laws facts come from laws.py)."""
    import subprocess
    import sys

    code = ("import sys\nfrom handeye_core.presets import load_builtin\n"
            "load_builtin('ibvs-circle')\nload_builtin('paper-simulation')\n"
            "print('numba' in sys.modules, 'handeye_core.controllers' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=CORE.parent, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "False"]


def test_architecture_md_lists_every_layer_and_module_as_layers_does() -> None:
    """docs/architecture.md's tables of layers have a row per layer of LAYERS (the core) and of
    APP_LAYERS (app/), naming exactly that layer's modules or parts (a package as ``name/``)."""
    import re

    text = (Path(__file__).resolve().parent.parent / "docs" / "architecture.md").read_text()
    core, app = text.split("## app/ in layers", 1)  # the core's table, then app/'s
    for table, layers in ((core, LAYERS), (app, APP_LAYERS)):
        rows = re.findall(r"^\| (\d+) [^|]*\| ([^|]*) \|", table, flags=re.M)
        assert [int(n) for n, _ in rows] == list(range(len(layers)))
        for (n, names), layer in zip(rows, layers):
            shown = {m.rstrip("/") for m in re.findall(r"`([^`]+)`", names)}
            assert shown == set(layer), f"layer {n}: docs {sorted(shown)} vs {sorted(layer)}"


# -- app/ -------------------------------------------------------------------------------------
APP = CORE.parent / "app"

#: app/'s parts, lowest first, as the core's: a part may import from its own layer or below.
#: server: the web server and the one place viser's private API is used (imports no other part);
#: runtime: state owned off viser's callback threads (no GUI); report: the figure reports;
#: gui: the dashboard; cli and rig: the commands (a subcommand's module is loaded by name, so
#: the parser imports none of them; rig reuses the dashboard's widgets and the CLI's arguments).
APP_LAYERS: tuple[tuple[str, ...], ...] = (
    ("server",),
    ("runtime", "report"),
    ("gui",),
    ("cli", "rig"),
)
APP_LAYER_OF = {name: i for i, layer in enumerate(APP_LAYERS) for name in layer}
#: No module of app/ is longer than this many lines (a file near it is split by job first;
#: the longest, runtime/cluster.py, is 421).
APP_MAX_LINES = 440


def _app_modules() -> list[Path]:
    return sorted(p for p in APP.rglob("*.py") if "__pycache__" not in p.parts)


def _app_part(path: Path) -> str:
    return path.relative_to(APP).parts[0].removesuffix(".py")


def app_imports(path: Path) -> set[str]:
    """The modules of app ``path`` imports anywhere in its code, as dotted names."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("app.")}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and \
                node.module.startswith("app."):
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names
                      if (APP.parent / (node.module + "." + a.name).replace(".", "/")).with_suffix(
                          ".py").is_file()}
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            raise AssertionError(f"{path}: app/ imports absolutely (from app.x import y)")
    return found


def _dotted(path: Path) -> str:
    parts = list(path.relative_to(APP.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_every_part_of_app_has_a_layer():
    parts = {_app_part(p) for p in _app_modules()} - {"__init__"}
    assert parts == set(APP_LAYER_OF), f"parts of app/ and APP_LAYERS differ: {sorted(parts)}"


@pytest.mark.parametrize("path", _app_modules(), ids=lambda p: str(p.relative_to(APP)))
def test_app_module_imports_only_its_layer_or_below(path):
    part = _app_part(path)
    if part == "__init__":
        return
    up = sorted({m for m in app_imports(path) if APP_LAYER_OF[m.split(".")[1]] >
                 APP_LAYER_OF[part]})
    assert not up, (f"app/{path.relative_to(APP)} (layer {APP_LAYER_OF[part]}, {part}) imports "
                    f"from a higher layer: {up}")


def test_no_import_cycle_between_app_modules():
    """No two files of app/ import each other, directly or round a longer circle."""
    graph = {_dotted(p): {m for m in app_imports(p) if m != _dotted(p)} for p in _app_modules()}
    state: dict[str, int] = {}

    def visit(node: str, trail: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                pytest.fail("import circle in app/: " + " -> ".join(trail[trail.index(nxt):]
                                                                      + [nxt]))
            if nxt not in state:
                visit(nxt, trail + [nxt])
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])


def test_the_app_check_sees_lazy_imports_and_module_names():
    code = ("def f():\n    from app.gui.widgets import scene\n    import app.server.origin\n"
            "from app.runtime.runner import Runner\n")
    import unittest.mock

    with unittest.mock.patch.object(Path, "read_text", lambda self, encoding=None: code):
        got = app_imports(APP / "rig" / "probe.py")
    assert got == {"app.gui.widgets", "app.gui.widgets.scene", "app.server.origin",
                   "app.runtime.runner"}


def test_runtime_imports_no_gui_and_server_no_other_part():
    """The two rules the layers exist for, spelled out (the table above implies them)."""
    for path in _app_modules():
        parts = {m.split(".")[1] for m in app_imports(path)}
        if _app_part(path) == "runtime":
            assert "gui" not in parts, path
        if _app_part(path) == "server":
            assert parts <= {"server"}, path


@pytest.mark.parametrize("path", _app_modules(), ids=lambda p: str(p.relative_to(APP)))
def test_no_app_module_is_over_the_size_limit(path):
    lines = len(path.read_text(encoding="utf-8").splitlines())
    assert lines <= APP_MAX_LINES, (f"app/{path.relative_to(APP)} has {lines} lines (at most "
                                    f"{APP_MAX_LINES}): split it by job")
