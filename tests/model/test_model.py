"""The MuJoCo model carries the paper's parameters in the conventions' frames and order."""

import pathlib
import subprocess
import sys
import zipfile

import mujoco
import numpy as np
import pytest

import tiltbot_mj
from tiltbot_mj.model import mjcf as tm

L, LF, HF = 0.205, 0.2, 0.00706
ML, MF = 0.107, 0.299


def test_names_and_order(model):
    assert [model.joint(i).name for i in range(model.njnt)] == list(tm.JOINT_NAMES)
    assert model.nq == model.nv == 8 and model.nu == 5
    # motors drive beta1..beta5 in order, as pure torques
    for i in range(5):
        assert model.actuator_trnid[i, 0] == model.joint(f"beta{i + 1}").id
        assert model.actuator_gear[i, 0] == 1.0
    # slide x, slide z, then hinges about -y
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_SLIDE
    assert model.jnt_type[1] == mujoco.mjtJoint.mjJNT_SLIDE
    np.testing.assert_array_equal(model.jnt_axis[0], [1, 0, 0])
    np.testing.assert_array_equal(model.jnt_axis[1], [0, 0, 1])
    for j in range(2, 8):
        assert model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_array_equal(model.jnt_axis[j], [0, -1, 0])


def test_paper_masses_and_inertias(model):
    for name in tm.LINK_NAMES:
        b = model.body(name).id
        assert model.body_mass[b] == ML
        np.testing.assert_allclose(model.body_ipos[b], [0, 0, L / 2], atol=0)
        np.testing.assert_allclose(model.body_inertia[b][1], ML * L**2 / 12, rtol=1e-15)
    for name in tm.FOOT_BODIES:
        b = model.body(name).id
        assert model.body_mass[b] == MF
        np.testing.assert_allclose(model.body_ipos[b], [0, 0, HF / 2], atol=1e-15)
        np.testing.assert_allclose(model.body_inertia[b][1], MF * (LF**2 + HF**2) / 12, rtol=1e-15)
    assert np.isclose(model.body_mass.sum(), 4 * ML + 2 * MF)
    # foot geometry: box of the paper's length and height, sole at the body origin
    for name in tm.FOOT_BODIES:
        g = model.geom(name).id
        np.testing.assert_allclose(2 * model.geom_size[g][[0, 2]], [LF, HF], rtol=1e-15)
        np.testing.assert_allclose(model.geom_pos[g], [0, 0, HF / 2], atol=1e-15)


def test_params_from_model_equal_paper_defaults(model):
    a, b = tm.Params.from_mjmodel(model), tm.Params()
    for f in a.__dataclass_fields__:
        assert getattr(a, f) == pytest.approx(getattr(b, f), rel=1e-14), f


def test_straight_configuration(model, data):
    """All beta = 0: chain straight up, opposite foot on top with its sole facing up."""
    mujoco.mj_kinematics(model, data)
    hip = data.xanchor[model.joint("beta3").id]
    np.testing.assert_allclose(hip, [0, 0, HF + 2 * L], atol=1e-15)
    top = HF + 4 * L + HF
    np.testing.assert_allclose(data.site("opp_sole").xpos, [0, 0, top], atol=1e-14)
    # the opposite foot's local +z (sole -> ankle) points down: sole up
    np.testing.assert_allclose(
        data.xmat[model.body("foot_opp").id].reshape(3, 3)[:, 2], [0, 0, -1], atol=1e-15
    )
    np.testing.assert_allclose(data.site("ref_edge_neg").xpos, [-LF / 2, 0, 0], atol=1e-15)
    np.testing.assert_allclose(data.site("ref_edge_pos").xpos, [LF / 2, 0, 0], atol=1e-15)


def test_positive_alpha_tilts_about_left_edge(model, data):
    data.qpos[2] = 0.2
    mujoco.mj_kinematics(model, data)
    # counter-clockwise on screen: the +x end rises, the left (-x) end goes down
    assert data.site("ref_edge_pos").xpos[2] > 0 > data.site("ref_edge_neg").xpos[2]


def _hold(model, data, steps):
    """Hold the joints near zero with a stiff PD and step; returns eta per step."""
    eta = np.empty(steps)
    for i in range(steps):
        data.ctrl[:] = -50 * data.qpos[3:] - 5 * data.qvel[3:]
        mujoco.mj_step(model, data)
        eta[i] = data.qpos[1]
    return eta


def test_drop_lands_plastically(model, data):
    """A 3 cm drop: touchdown at sqrt(2h/g), no bounce, sub-millimetre penetration at rest."""
    h = 0.03
    data.qpos[1] = h
    eta = _hold(model, data, 800)
    t = model.opt.timestep * np.arange(1, eta.size + 1)
    touch = t[np.argmax(eta <= 0)]
    assert touch == pytest.approx(np.sqrt(2 * h / 9.81), abs=2 * model.opt.timestep)
    after = eta[np.argmax(eta <= 0) :]
    # plastic: once down it never lifts off again (no bounce above the resting penetration)
    assert after.max() < 1e-4
    assert -after.min() < 3e-3  # peak penetration during the impact
    assert -eta[-1] < 2e-4  # resting penetration
    assert abs(data.qvel[1]) < 1e-6


def test_no_sliding_under_moderate_lateral_load(model, data):
    """A horizontal push of 20 % of the weight on the standing robot does not make the foot slide."""
    data.qpos[1] = -1e-5
    _hold(model, data, 200)
    x0 = data.qpos[0]
    weight = model.body_mass.sum() * 9.81
    data.xfrc_applied[model.body("link2").id, 0] = 0.2 * weight
    for _ in range(500):
        data.ctrl[:] = -50 * data.qpos[3:] - 5 * data.qvel[3:]
        mujoco.mj_step(model, data)
    assert abs(data.qpos[0] - x0) < 1e-4


def test_load_model_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        tiltbot_mj.load_model(tmp_path / "missing.xml")
    with pytest.raises(ValueError, match="not a file"):
        tiltbot_mj.load_model(tmp_path)
    p = tmp_path / "text.xml"
    p.write_text("hello")
    with pytest.raises(ValueError, match="not XML"):
        tiltbot_mj.load_model(p)
    p.write_text("<mujoco><worldbody><geom type='nonsense'/></worldbody></mujoco>")
    with pytest.raises(ValueError, match="MuJoCo rejected"):
        tiltbot_mj.load_model(p)
    p.write_text(
        "<mujoco><worldbody><body><joint type='hinge'/><geom size='.1'/></body>"
        "</worldbody></mujoco>"
    )
    with pytest.raises(ValueError, match="not a tiltbot"):
        tiltbot_mj.load_model(p)


@pytest.mark.slow  # builds a wheel
def test_wheel_ships_model_and_scenarios(tmp_path):
    """A non-editable install finds the model: the wheel carries models/ and scenarios/."""
    root = pathlib.Path(tiltbot_mj.__file__).resolve().parent.parent
    if not (root / "pyproject.toml").is_file():
        pytest.skip("not a source checkout")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(root),
        ],
        check=True,
        capture_output=True,
    )
    wheel = next(tmp_path.glob("tiltbot_mj-*.whl"))
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        xml = zf.read("tiltbot_mj/_data/models/tiltbot.xml")
    assert xml == (root / "models" / "tiltbot.xml").read_bytes()
    shipped = {n.rsplit("/", 1)[1] for n in names if n.startswith("tiltbot_mj/_data/scenarios/")}
    assert shipped == {p.name for p in (root / "scenarios").glob("*.toml")}
    # and load_model reads the shipped copy when the package is installed elsewhere
    target = tmp_path / "site"
    with zipfile.ZipFile(wheel) as zf:
        zf.extractall(target)
    code = (
        "import tiltbot_mj, tiltbot_mj.model.paths as p; m = tiltbot_mj.load_model(); "
        "print(p.default_model_path()); assert m.nq == 8"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"},
    )
    assert out.returncode == 0, out.stderr
    assert str(target) in out.stdout
