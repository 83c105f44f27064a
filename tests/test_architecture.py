"""The package's shape: layers import only downwards, modules stay readable, the public names
load lazily from a bare ``import tiltbot_mj`` and keep their signatures.

The layers, lowest first (``docs/index.md``)::

    model -> contact -> control -> hybrid -> motions -> sim -> studies -> apps

Every import is read from the source (also those inside functions), so a late import that
reaches up a layer fails here as well.
"""

from __future__ import annotations

import ast
import inspect
import json
import pathlib
import subprocess
import sys

import pytest

PKG = pathlib.Path(__file__).resolve().parents[1] / "tiltbot_mj"
# rank of each layer; the hybrid engine runs the controller (its compiled rows call the
# control law), so it sits above control
LAYERS = {
    "_compile": 0,
    "_mjlib": 0,
    "model": 1,
    "contact": 2,
    "control": 3,
    "hybrid": 4,
    "motions": 5,
    "sim": 6,
    "studies": 7,
    "apps": 8,
}
# the package's faces: __init__ (lazy names) and the public-name aliases of deeper modules
FACES = {"__init__", "__main__", "analytic", "zmp", "env", "gym"}
FACE_TARGET = {
    "analytic": "model",
    "zmp": "contact",
    "env": "apps",
    "gym": "apps",
    "load_model": "model",
}
# "about 600 lines" a module (the formatter's one-argument-per-line layout may add a few)
MAX_MODULE_LINES, MAX_CLASS_LINES, MAX_FUNCTION_LINES = 620, 300, 100


def _modules():
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG)
        if rel.parts[0] == "model" and "_generated" in rel.parts:
            continue  # generated code
        yield rel, path


def _layer_of(rel: pathlib.Path) -> str | None:
    first = rel.parts[0].removesuffix(".py")
    return None if first in FACES else first


def _imported_layers(tree: ast.AST):
    """(line, layer) of every tiltbot_mj import in the tree, at any depth."""
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "tiltbot_mj":
                for a in node.names:
                    if a.name != "__version__":  # the package's own metadata
                        yield node.lineno, FACE_TARGET.get(a.name, a.name)
                continue
            names = [node.module]
        for name in names:
            parts = name.split(".")
            if parts[0] == "tiltbot_mj" and len(parts) > 1:
                yield node.lineno, FACE_TARGET.get(parts[1], parts[1])


def test_every_module_belongs_to_a_layer():
    for rel, _ in _modules():
        layer = _layer_of(rel)
        assert layer is None or layer in LAYERS, f"{rel}: not in a layer {sorted(LAYERS)}"


def test_layers_import_only_downwards():
    bad = []
    for rel, path in _modules():
        layer = _layer_of(rel)
        if layer is None:
            continue
        for line, target in _imported_layers(ast.parse(path.read_text())):
            assert target in LAYERS, f"{rel}:{line} imports tiltbot_mj.{target}"
            if target == layer:
                continue
            if LAYERS[target] >= LAYERS[layer]:
                bad.append(f"{rel}:{line} ({layer}) imports {target}")
    assert not bad, "imports against the layer order:\n" + "\n".join(bad)


def test_only_the_command_line_imports_the_command_line():
    for rel, path in _modules():
        if str(rel) in ("apps/cli.py", "__main__.py"):
            continue
        src = path.read_text()
        tree = ast.parse(src)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                mods = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            else:
                continue
            assert "tiltbot_mj.apps.cli" not in mods, f"{rel}:{node.lineno} imports the cli"


def _is_kernel(node) -> bool:
    """A numba kernel (decorated with ``_jit``): may be long where numba needs it."""
    return any(isinstance(d, ast.Name) and d.id in ("_jit", "jit") for d in node.decorator_list)


def test_modules_classes_and_functions_stay_readable():
    too_long = []
    for rel, path in _modules():
        src = path.read_text()
        n = len(src.splitlines())
        if n > MAX_MODULE_LINES:
            too_long.append(f"{rel}: {n} lines (module limit {MAX_MODULE_LINES})")
        for node in ast.walk(ast.parse(src)):
            length = getattr(node, "end_lineno", 0) - getattr(node, "lineno", 0) + 1
            if isinstance(node, ast.ClassDef) and length > MAX_CLASS_LINES:
                too_long.append(f"{rel}: class {node.name} {length} lines")
            if (
                isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
                and length > MAX_FUNCTION_LINES
                and not _is_kernel(node)
            ):
                too_long.append(f"{rel}: function {node.name} {length} lines")
    assert not too_long, "\n".join(too_long)


def test_a_bare_import_is_cheap_and_the_public_names_load_on_use():
    code = """
import json, sys
import tiltbot_mj
heavy = sorted(m for m in ("mujoco", "dm_control", "numba", "scipy", "matplotlib")
               if m in sys.modules)
import mujoco
m = tiltbot_mj.load_model()
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
am = tiltbot_mj.analytic.AnalyticModel.from_mjmodel(m)
import tiltbot_mj.analytic as alias
out = dict(heavy=heavy,
           z=tiltbot_mj.contact.classify(m, d).z,
           same_module=alias is tiltbot_mj.model.analytic,
           mass=float(am.mass_matrix(d.qpos)[0, 0]),
           filter=type(tiltbot_mj.control.ZmpFilter(m, margin=0.02, variant="all")).__name__,
           hybrid=type(tiltbot_mj.hybrid.HybridSimulator(am)).__name__,
           zmp=callable(tiltbot_mj.zmp.measured_zmp),
           env=callable(tiltbot_mj.env.load))
print(json.dumps(out))
"""
    r = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=PKG.parent.parent,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["heavy"] == [], f"import tiltbot_mj loads {out['heavy']}"
    assert out["same_module"]
    # the mass matrix's (xi, xi) entry is the total mass (1.026 kg in the shipped model)
    assert out["mass"] == pytest.approx(1.026, rel=1e-9)
    assert out["filter"] == "ZmpFilter" and out["hybrid"] == "HybridSimulator"
    assert out["zmp"] and out["env"]


def test_public_signatures():
    import tiltbot_mj

    def params(f):
        return list(inspect.signature(f).parameters)

    assert params(tiltbot_mj.load_model) == ["path"]
    assert inspect.signature(tiltbot_mj.load_model).parameters["path"].default is None
    zf = inspect.signature(tiltbot_mj.control.ZmpFilter).parameters
    assert {"margin", "variant"} <= set(zf)
    for name, nargs in (("bounds", 1), ("predict", 2), ("correct", 2)):  # (data[, beta_dd])
        required = [
            p
            for p in inspect.signature(
                getattr(tiltbot_mj.control.ZmpFilter, name)
            ).parameters.values()
            if p.default is p.empty
        ]
        assert len(required) == 1 + nargs, name
    sim = tiltbot_mj.hybrid.HybridSimulator
    assert params(sim.impact)[1:4] == ["q", "qd_minus", "z_plus"]
    assert params(sim.simulate)[1:5] == ["q0", "qd0", "t_end", "torque"]
    am = tiltbot_mj.analytic.AnalyticModel
    for name in ("mass_matrix", "bias", "gravity", "edge_positions", "edge_jacobians"):
        assert callable(getattr(am, name))
    assert callable(am.from_mjmodel)
    assert callable(tiltbot_mj.contact.ContactClassifier)


def test_face_modules_are_the_deep_modules():
    """``import tiltbot_mj.env`` (and the other faces) gives the module of its layer."""
    import importlib

    for face, deep in (
        ("tiltbot_mj.env", "tiltbot_mj.apps.env"),
        ("tiltbot_mj.zmp", "tiltbot_mj.contact.zmp"),
        ("tiltbot_mj.analytic", "tiltbot_mj.model.analytic"),
        ("tiltbot_mj.gym", "tiltbot_mj.apps.gym"),
    ):
        assert importlib.import_module(face) is importlib.import_module(deep), face
