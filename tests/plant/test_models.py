"""The robot description: paper numbers, and MuJoCo and Pinocchio models that agree."""

import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from cheetah3_gym import JOINT_NAMES, LEG_NAMES, Cheetah3Params, mujoco_model, pinocchio_model
from cheetah3_gym.plant.kinematics import LegKinematics
from cheetah3_gym.plant.params import nominal_joint_angles


@pytest.fixture(scope="module")
def models():
    return mujoco_model(), pinocchio_model()


def _random_configuration(rng):
    q = np.zeros(19)
    q[:3] = rng.normal(size=3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] = rng.uniform(-1.5, 1.5, 12)
    return q


def _to_pinocchio(q):
    qp = q.copy()
    qp[3:7] = [q[4], q[5], q[6], q[3]]
    return qp


def test_table_one_and_two_numbers():
    p = Cheetah3Params()
    assert p.total_mass == 45.0
    assert p.body_inertia == (0.35, 2.1, 2.1)
    assert (p.body_length, p.body_width, p.body_height) == (0.6, 0.256, 0.2)
    assert p.thigh_length == p.shank_length == 0.34
    assert p.gear_ratio == 7.67
    np.testing.assert_allclose(p.joint_max_torque, [230, 230, 230 * 1.15])
    np.testing.assert_allclose(p.joint_max_speed, [21, 21, 21 / 1.15])
    assert p.link_mass_all_legs == pytest.approx(2.7)
    assert p.link_mass_all_legs / p.total_mass == pytest.approx(0.06, abs=0.005)
    assert p.abad_range[1] > math.radians(45) and p.abad_range[0] < -math.radians(45)
    assert p.knee_range[1] - p.knee_range[0] == pytest.approx(math.radians(330))
    assert p.hip_range is None


def test_mujoco_model_matches_the_paper(models):
    m, _ = models
    assert sum(m.body_mass) == pytest.approx(45.0)
    trunk = m.body("trunk").id
    np.testing.assert_allclose(m.body_inertia[trunk], [0.35, 2.1, 2.1])
    for name in JOINT_NAMES:
        assert m.actuator(name).trnid[0] == m.joint(name).id
    for leg in LEG_NAMES:
        knee = m.joint(f"{leg}_knee")
        assert knee.range[1] - knee.range[0] == pytest.approx(math.radians(330))
        assert not m.jnt_limited[m.joint(f"{leg}_hip").id]  # continuous hip
        assert m.actuator(f"{leg}_knee").ctrlrange[1] == pytest.approx(230 * 1.15)
        assert m.actuator(f"{leg}_abad").ctrlrange[1] == pytest.approx(230)
    # Current loop: 400 Hz first-order lag.
    assert m.actuator_dynprm[0, 0] == pytest.approx(1 / (2 * math.pi * 400))
    assert m.site("imu").bodyid[0] == trunk


def test_mass_and_total_agree(models):
    m, pm = models
    assert pin.computeTotalMass(pm) == pytest.approx(sum(m.body_mass), abs=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_mujoco_and_pinocchio_agree(models, seed):
    m, pm = models
    rng = np.random.default_rng(seed)
    d = mujoco.MjData(m)
    pd = pm.createData()
    q = _random_configuration(rng)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    qp = _to_pinocchio(q)
    pin.computeJointJacobians(pm, pd, qp)
    pin.framesForwardKinematics(pm, pd, qp)
    # Velocity coordinates: MuJoCo's free joint uses world linear velocity, Pinocchio body.
    rot = d.xmat[m.body("trunk").id].reshape(3, 3)
    t = np.eye(18)
    t[:3, :3] = rot
    mass_mj = np.zeros((18, 18))
    mujoco.mj_fullM(m, d, mass_mj)
    mass_pin = pin.crba(pm, pd, qp)
    mass_pin = np.triu(mass_pin) + np.triu(mass_pin, 1).T
    np.testing.assert_allclose(t.T @ mass_mj @ t, mass_pin, atol=1e-12)
    for leg in LEG_NAMES:
        site = m.site(f"{leg}_foot").id
        fid = pm.getFrameId(f"{leg}_foot")
        np.testing.assert_allclose(d.site_xpos[site], pd.oMf[fid].translation, atol=1e-12)
        jac_mj = np.zeros((3, 18))
        mujoco.mj_jacSite(m, d, jac_mj, None, site)
        jac_pin = pin.getFrameJacobian(pm, pd, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        np.testing.assert_allclose(jac_mj @ t, jac_pin, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_closed_form_kinematics_match_mujoco(models, seed):
    m, _ = models
    rng = np.random.default_rng(100 + seed)
    d = mujoco.MjData(m)
    q = _random_configuration(rng)
    d.qpos[:] = q
    d.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]
    mujoco.mj_forward(m, d)
    kin = LegKinematics()
    p, jac = kin.forward(q[7:])
    for i, leg in enumerate(LEG_NAMES):
        site = m.site(f"{leg}_foot").id
        np.testing.assert_allclose(p[i], d.site_xpos[site], atol=1e-12)
        jac_mj = np.zeros((3, 18))
        mujoco.mj_jacSite(m, d, jac_mj, None, site)
        np.testing.assert_allclose(jac[i], jac_mj[:, 6 + 3 * i : 9 + 3 * i], atol=1e-12)


def _max_vertical_force(jac, tau_max):
    """Largest purely vertical ground force the leg supports: |Jᵀ f| ≤ τ_max, f = (0, 0, F)."""
    col = np.abs(jac[2])  # torques per newton of vertical force
    return float(np.min(tau_max[col > 1e-9] / col[col > 1e-9]))


def test_force_capability_of_section_2b():
    """Sec. II-B: > 700 N per leg minimally extended, > 1000 N at 70 % extension."""
    p = Cheetah3Params()
    kin = LegKinematics(p)
    full = p.thigh_length + p.shank_length
    for extension, required in ((0.45, 700.0), (0.7, 1000.0)):
        height = extension * full + p.foot_radius
        q = nominal_joint_angles(p, height)
        _, jac = kin.forward(q)
        assert _max_vertical_force(jac[0], p.joint_max_torque) > required
    # And it is the knee that limits: halve the knee torque and the claim fails.
    q = nominal_joint_angles(p, 0.7 * full + p.foot_radius)
    _, jac = kin.forward(q)
    assert _max_vertical_force(jac[0], p.joint_max_torque * [1, 1, 0.5]) < 1000.0


def test_knees_forward_and_backward_put_feet_under_the_hips():
    kin = LegKinematics()
    for knees, sign in (("forward", 1), ("backward", -1)):
        q = nominal_joint_angles(height=0.45, knees=knees)
        assert np.sign(q[2]) == sign
        p, _ = kin.forward(q)
        np.testing.assert_allclose(p[:, 0], Cheetah3Params().hip_positions[:, 0], atol=1e-12)
        np.testing.assert_allclose(p[:, 2], -0.43, atol=1e-12)


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="total_mass"):
        Cheetah3Params(total_mass=-1.0)
    with pytest.raises(ValueError, match="expected finite"):
        Cheetah3Params(thigh_length=float("nan"))
    with pytest.raises(ValueError, match="legs weigh"):
        Cheetah3Params(total_mass=5.0)
    with pytest.raises(ValueError, match="knees"):
        nominal_joint_angles(knees="sideways")
    with pytest.raises(ValueError, match="height"):
        nominal_joint_angles(height=0.9)


def test_params_change_the_models():
    p = Cheetah3Params(total_mass=50.0, thigh_length=0.3)
    m = mujoco_model(p)
    assert sum(m.body_mass) == pytest.approx(50.0)
    assert pin.computeTotalMass(pinocchio_model(p)) == pytest.approx(50.0)
    assert m.body_pos[m.body("FR_shank").id][2] == pytest.approx(-0.3)
