"""The agent kinds' declarations against MuJoCo: how each kind reads x and x_dot from qpos/qvel and turns a
generalised torque into actuator controls, checked through the engine's accelerations against the kind's
model (M x_ddot + C x_dot + D + G = tau); the chain plant's replication and layout.

Each tolerance is the largest error measured on these seeds times a stated margin (``max_err``).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ppc_mj.agents import AGENT_KINDS, AgentKind
from ppc_mj.agents.chain import ChainKind
from ppc_mj.agents.spacecraft import SpacecraftKind, coordinate_map_into
from ppc_mj.controllers.baseline import BaselineController
from ppc_mj.errors import ModelError
from ppc_mj.maths.attitude import Z_dot, Z_inv
from ppc_mj.physics.chains import ChainPlant
from ppc_mj.physics.plant import Plant


def _mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", A, x)


def test_every_kind_declares_the_interface():
    """Both kinds are registered under their names and declare P, coordinate names and parameter names."""
    assert set(AGENT_KINDS.names()) == {"chain", "spacecraft"}
    for kind in (SpacecraftKind(), ChainKind("arm2.xml"), ChainKind("arm3.xml")):
        assert isinstance(kind, AgentKind) and AGENT_KINDS.get(kind.name, "agents.kind") is type(kind)
        assert len(kind.coordinate_names) == kind.P and kind.mjcf.exists()
        assert len(kind.theta_names) == len(set(kind.theta_names))


def test_spacecraft_kind_reads_the_mrp_and_applies_Z_transpose(record_property, theta, random_mrp):
    """SpacecraftKind.state on the plant's qpos/qvel rows gives the plant's MRP on the branch nearest the
    reference and x_dot = Z(x) omega_B; actuator_commands(x, tau) = Z^T tau (the baselines' body torque), and
    MuJoCo driven by it accelerates as the attitude model says: M x_ddot + C x_dot = tau, with x_ddot =
    Z omega_dot + Z_dot omega from qacc; 4 spacecraft, 30 draws, |x| up to 3. Measured relative 2.7e-14;
    tolerance 1e-12."""
    n, kind = 4, SpacecraftKind()
    plant = Plant.build(n, theta)
    model = kind.model(theta)
    rng = np.random.default_rng(40)
    err = 0.0
    for _ in range(30):
        x_true, w = random_mrp(rng, n), rng.normal(size=(n, 3))
        plant.set_attitude(x_true, w)
        rows = (plant.data.qpos.reshape(n, 7), plant.data.qvel.reshape(n, 6))
        x, x_dot = kind.state(*rows, reference=x_true)
        np.testing.assert_allclose(x, x_true, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(x, plant.mrp(x_true), rtol=0, atol=0)
        tau = rng.normal(size=(n, 3))
        u_B = kind.actuator_commands(x, tau)
        np.testing.assert_allclose(u_B, BaselineController.body_torque(x, tau), rtol=1e-13, atol=1e-14)
        plant.torque[:] = u_B
        mujoco.mj_forward(plant.model, plant.data)
        w_dot = plant.data.qacc.reshape(n, 6)[:, 3:]
        x_ddot = _mv(np.linalg.inv(Z_inv(x)), w_dot) + _mv(Z_dot(x, x_dot), w)
        lhs = _mv(model.mass_matrix(x), x_ddot) + _mv(model.coriolis_matrix(x, x_dot), x_dot)
        lhs += model.friction(x_dot) + model.gravity(x)
        err = max(err, float(np.abs(lhs - tau).max() / np.abs(tau).max()))
    record_property("max_err", err)
    assert err < 1e-12
    A = np.zeros((n, 3, 3))
    coordinate_map_into(x, A)
    np.testing.assert_allclose(A, Z_inv(x), rtol=1e-13, atol=1e-14)
    with pytest.raises(ModelError, match="give theta"):
        kind.model()


@pytest.mark.parametrize("name", ["arm2.xml", "arm3.xml"])
def test_chain_plant_replicates_the_arm_and_obeys_its_model(record_property, name):
    """N = 4 copies ``arm1..arm4`` with joints and motors in order; every agent's block of MuJoCo's M is the
    single arm's M and the blocks between agents are zero; with random states and joint torques on the motors,
    MuJoCo's qacc satisfies the kind's model M x_ddot + C x_dot + D(x_dot) + G = tau per agent (20 draws).
    Measured relative 8.8e-15; tolerance 1e-12."""
    kind, n = ChainKind(name), 4
    plant = ChainPlant.build(kind, n)
    m, P = plant.model, kind.P
    names = [f"arm{k}/{j}" for k in range(1, n + 1) for j in kind.joint_names]
    assert [m.joint(i).name for i in range(m.njnt)] == names == [m.actuator(i).name for i in range(m.nu)]
    model = kind.model()
    rng = np.random.default_rng(41)
    err = 0.0
    for _ in range(20):
        x, x_dot, tau = rng.uniform(-np.pi, np.pi, (n, P)), rng.normal(size=(n, P)), 2.0 * rng.normal(size=(n, P))
        plant.set_state(x, x_dot)
        plant.torque[:] = kind.actuator_commands(x, tau)
        mujoco.mj_forward(m, plant.data)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, plant.data, M)
        blocks = M.reshape(n, P, n, P).transpose(0, 2, 1, 3)
        np.testing.assert_allclose(blocks[np.arange(n), np.arange(n)], model.mass_matrix(x), rtol=0, atol=1e-14)
        assert not np.any(blocks[~np.eye(n, dtype=bool)])
        sx, sx_dot = kind.state(plant.x, plant.x_dot)
        np.testing.assert_array_equal(sx, x)
        np.testing.assert_array_equal(sx_dot, x_dot)
        x_ddot = plant.data.qacc.reshape(n, P)
        lhs = (_mv(model.mass_matrix(x), x_ddot) + _mv(model.coriolis_matrix(x, x_dot), x_dot) + model.friction(x_dot)
               + model.gravity(x))
        err = max(err, float(np.abs(lhs - tau).max() / np.abs(tau).max()))
    record_property("max_err", err)
    assert err < 1e-12


def test_a_unit_torque_moves_only_its_own_arm():
    """ctrl = 1 on arm2/elbow (found by name), every arm at rest: only arm 2's joints accelerate, by
    M^-1 (e_elbow - G), the others by -M^-1 G (gravity alone)."""
    kind, n = ChainKind("arm2.xml"), 3
    plant = ChainPlant.build(kind, n)
    model = kind.model()
    x = np.random.default_rng(42).uniform(-1, 1, (n, 2))
    plant.set_state(x, np.zeros((n, 2)))
    plant.data.ctrl[mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_ACTUATOR, "arm2/elbow")] = 1.0
    mujoco.mj_forward(plant.model, plant.data)
    tau = np.zeros((n, 2))
    tau[1, 1] = 1.0
    expected = np.linalg.solve(model.mass_matrix(x), (tau - model.gravity(x))[..., None])[..., 0]
    np.testing.assert_allclose(plant.data.qacc.reshape(n, 2), expected, rtol=1e-12, atol=1e-13)
    assert plant.torque[1, 1] == 1.0 and plant.torque.sum() == 1.0


def test_a_chain_whose_motors_are_not_the_joint_torques_is_refused(tmp_path):
    """A motor with gear other than 1, a joint without its motor and a missing root body are ModelErrors that
    name what to change."""
    text = (ChainKind("arm2.xml").mjcf).read_text()
    geared = tmp_path / "geared.xml"
    motor = '<motor name="elbow" joint="elbow"/>'
    geared.write_text(text.replace(motor, '<motor name="elbow" joint="elbow" gear="50"/>'))
    with pytest.raises(ModelError, match="gear 50"):
        ChainPlant.build(ChainKind(geared), 2)
    one = tmp_path / "one_motor.xml"
    one.write_text(text.replace(motor, ""))
    with pytest.raises(ModelError, match="1 motors for 2 joints"):
        ChainPlant.build(ChainKind(one), 2)
    with pytest.raises(ModelError, match="has no body 'robot'"):
        ChainPlant.build(ChainKind("arm2.xml", root="robot"), 2)
