"""The chain kind's Pinocchio model (``agents.chain``) against MuJoCo on the same MJCF, for each shipped arm:
M, C x_dot + G, D and the regressor of eq. (2) against ``mj_fullM``, ``qfrc_bias``, ``qfrc_passive`` and
``mj_inverse`` at random states; Property 2 and the four-argument regressor against the Christoffel symbols
of MuJoCo's M by finite differences; the energy balance along a MuJoCo trajectory; the regressor's rank.

Errors are relative to the largest entry of the compared quantity unless a docstring says otherwise; each
tolerance is the largest error measured on these seeds times a stated margin (recorded as ``max_err``).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from ppc_mj.agents import AGENT_KINDS, kappa, mass_matrix_of
from ppc_mj.agents.chain import ChainKind, ChainModel
from ppc_mj.errors import ModelError

ARMS = ["arm2.xml", "arm3.xml"]
SAMPLES = 100


@pytest.fixture(scope="module", params=ARMS)
def arm(request) -> tuple[ChainKind, ChainModel, mujoco.MjModel, mujoco.MjData]:
    """The kind, its Pinocchio model with the MJCF's (true) parameters, and MuJoCo's model of one arm."""
    kind = ChainKind(request.param)
    m = mujoco.MjModel.from_xml_path(str(kind.mjcf))
    return kind, kind.model(), m, mujoco.MjData(m)


def _states(rng: np.random.Generator, P: int, n: int = SAMPLES) -> tuple[np.ndarray, ...]:
    """Random (a, b, c, d): joint positions uniform in (-pi, pi), the rest standard normal times 2."""
    return rng.uniform(-np.pi, np.pi, size=(n, P)), *(2.0 * rng.normal(size=(3, n, P)))


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def _mujoco(m: mujoco.MjModel, d: mujoco.MjData, q: np.ndarray, v: np.ndarray | None = None,
            a: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """MuJoCo's M, qfrc_bias and qfrc_passive at (q, v), and qfrc_inverse for the acceleration a."""
    d.qpos[:], d.qvel[:] = q, 0.0 if v is None else v
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    out = {"M": M, "bias": d.qfrc_bias.copy(), "passive": d.qfrc_passive.copy()}
    if a is not None:
        d.qacc[:] = a
        mujoco.mj_inverse(m, d)
        out["inverse"] = d.qfrc_inverse.copy()
    return out


def _christoffel(m: mujoco.MjModel, d: mujoco.MjData, q: np.ndarray, h: float = 1e-3) -> np.ndarray:
    """Gamma[i, j, k] = 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) of MuJoCo's M, each derivative by the
    fourth-order central difference (8 (M(+h) - M(-h)) - (M(+2h) - M(-2h))) / 12h."""
    P = len(q)
    dM = np.stack([(8 * (_mujoco(m, d, q + h * e)["M"] - _mujoco(m, d, q - h * e)["M"])
                    - (_mujoco(m, d, q + 2 * h * e)["M"] - _mujoco(m, d, q - 2 * h * e)["M"])) / (12 * h)
                   for e in np.eye(P)])  # dM[k, i, j] = dM_ij / dq_k
    return 0.5 * (np.einsum("kij->ijk", dM) + np.einsum("jik->ijk", dM) - np.einsum("ijk->ijk", dM))


def test_both_arms_are_registered_chains():
    """``chain`` is a registered kind; the arms have the joints, coordinates and parameters they declare:
    ten per moving body, then armature and damping per joint."""
    assert AGENT_KINDS.get("chain", "agents.kind") is ChainKind
    for name, joints, bodies in (("arm2.xml", ("shoulder", "elbow"), ("upper", "fore")),
                                 ("arm3.xml", ("yaw", "shoulder", "elbow"), ("turret", "upper", "fore"))):
        kind = ChainKind(name)
        assert len(joints) == kind.P and kind.joint_names == joints
        assert kind.coordinate_names == tuple(f"joint {j}" for j in joints)
        assert len(kind.theta_names) == 10 * len(bodies) + 2 * len(joints)
        assert kind.theta_names[:2] == (f"{bodies[0]}.m", f"{bodies[0]}.mcx")
        assert kind.theta_names[-1] == f"{joints[-1]}.damping"


def test_parameters_are_the_mjcf_inertials(arm):
    """theta_true holds each body's MJCF mass, m c and inertia about the joint origin (I_c + m (|c|^2 I - c c^T)),
    as MuJoCo compiled them, and each joint's armature and damping. Measured 2.2e-16; tolerance 1e-14."""
    kind, model, m, _ = arm
    theta = model.theta_true
    err = 0.0
    for k, body in enumerate(model.body_names):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.body_iquat[b])
        R = R.reshape(3, 3)
        mass, c = m.body_mass[b], m.body_ipos[b]
        I_origin = R @ np.diag(m.body_inertia[b]) @ R.T + mass * (c @ c * np.eye(3) - np.outer(c, c))
        want = np.concatenate([[mass], mass * c, I_origin[[0, 0, 1, 0, 1, 2], [0, 1, 1, 2, 2, 2]]])
        err = max(err, float(np.abs(theta[10 * k:10 * k + 10] - want).max()))
    np.testing.assert_array_equal(theta[-2 * kind.P:], np.concatenate([m.dof_armature, m.dof_damping]))
    assert err < 1e-14


def test_M_G_D_and_the_regressor_match_mujoco(record_property, arm):
    """At 100 random states: M(q) = mj_fullM, C(q, v) v + G(q) = qfrc_bias, D(v) = -qfrc_passive (the joints'
    damping), and Y(q, v, v, a) theta_true = qfrc_inverse (MuJoCo's inverse dynamics M a + bias - passive).
    Measured (absolute, the larger of the two arms): M 7.8e-16, bias 4.4e-15, D 0, Y theta 5.3e-15; tolerance
    1e-13."""
    kind, model, m, d = arm
    a, b, _, acc = _states(np.random.default_rng(11), kind.P)
    M, C, G, D = model.mass_matrix(a), model.coriolis_matrix(a, b), model.gravity(a), model.friction(b)
    Y = model.regressor(a, b, b, acc)
    truth = [_mujoco(m, d, a[i], b[i], acc[i]) for i in range(len(a))]
    errs = {"M": np.abs(M - np.stack([t["M"] for t in truth])).max(),
            "bias": np.abs(np.einsum("nij,nj->ni", C, b) + G - np.stack([t["bias"] for t in truth])).max(),
            "D": np.abs(D + np.stack([t["passive"] for t in truth])).max(),
            "Y": np.abs(Y @ model.theta - np.stack([t["inverse"] for t in truth])).max()}
    for key, value in errs.items():
        record_property(f"max_err_{key}", float(value))
    assert max(errs.values()) < 1e-13
    assert np.abs(D).max() > 0.1 and np.abs(G).max() > 1.0  # friction and gravity are there to be matched


def test_regressor_with_c_not_b_is_the_christoffel_sum(record_property, arm):
    """Eq. (2) with four independent arguments: Y(a, b, c, d) theta = M(a) d + sum_jk Gamma_ijk(a) b_j c_k
    + D(b) + G(a), Gamma the Christoffel symbols of MuJoCo's M by finite differences (h = 1e-3; truncation
    ~h^4, round-off ~1e-16 / h), on 30 random arguments; Y does not depend on the model's theta, and its C is
    symmetric, C(a, b) c = C(a, c) b. Measured 3.3e-13 (arm3), the finite differences' error (8e-12 at
    h = 3e-3); tolerance 1e-11."""
    kind, model, m, d = arm
    a, b, c, acc = _states(np.random.default_rng(12), kind.P, 30)
    Y = model.regressor(a, b, c, acc)
    err = 0.0
    for i in range(len(a)):
        truth = (_mujoco(m, d, a[i])["M"] @ acc[i] + np.einsum("ijk,j,k->i", _christoffel(m, d, a[i]), b[i], c[i])
                 + model.friction(b[i])[0] + model.gravity(a[i])[0])
        err = max(err, _rel(Y[i] @ model.theta, truth))
    record_property("max_err", err)
    assert err < 1e-11
    other = kind.model(model.perturbed(0.5, np.random.default_rng(3)))
    np.testing.assert_array_equal(other.regressor(a, b, c, acc), Y)
    zero = np.zeros_like(a)
    assert _rel(model.regressor(a, c, b, zero) - model.regressor(a, c, zero, zero),
                model.regressor(a, b, c, zero) - model.regressor(a, b, zero, zero)) < 1e-13


def test_M_dot_minus_2C_is_skew(record_property, arm):
    """Property 2: xi^T (M_dot - 2C) xi = 0, with M_dot = sum_k dM/dq_k v_k of MuJoCo's M by finite differences
    (h = 1e-3) and the model's C(q, v), on 30 random states: |N + N^T| / |M_dot| with N = M_dot - 2C. The model's
    C is the Christoffel C, which for these chains of one-degree-of-freedom joints is also what Pinocchio's
    computeCoriolisMatrix returns (measured 1.8e-14 apart relative to |C|; tolerance 1e-13). Measured 7.6e-11
    (arm2), the finite differences' error; tolerance 5e-9."""
    kind, model, m, d = arm
    q, v, _, _ = _states(np.random.default_rng(13), kind.P, 30)
    C = model.coriolis_matrix(q, v)
    err, gap = 0.0, 0.0
    for i in range(len(q)):
        # M_dot_ij = sum_k dM_ij/dq_k v_k = (Gamma_ijk + Gamma_jik) v_k
        Gam = _christoffel(m, d, q[i])
        M_dot = np.einsum("ijk,k->ij", Gam + np.swapaxes(Gam, 0, 1), v[i])
        N = M_dot - 2.0 * C[i]
        err = max(err, float(np.abs(N + N.T).max() / np.abs(M_dot).max()))
        gap = max(gap, _rel(pin.computeCoriolisMatrix(model.pin_model, model.pin_data, q[i], v[i]), C[i]))
    record_property("max_err", err)
    record_property("max_gap_pinocchio_C", gap)
    assert err < 5e-9 and gap < 1e-13


def test_energy_balance_along_a_mujoco_trajectory(record_property, arm):
    """d/dt (T + V) = x_dot^T (tau - D x_dot) along 3 s of MuJoCo (RK4) under a sinusoidal torque held per step,
    with the model's T = 1/2 x_dot^T M x_dot, V (Pinocchio's potential energy) and D: per step the work is
    tau^T (x_{k+1} - x_k) (exact for a held torque) minus the dissipation by the trapezoid rule. The balance's
    residual, relative to the work and dissipation, is that quadrature's: measured 3.6e-7 (arm3) at 1 ms and a
    quarter of its 2 ms value (ratio 4.00 and 4.04, second order); tolerance 2e-6 and ratio in (3.5, 4.5); a 1 %
    error in D would leave ~1e-3. The model's T + V also changes as MuJoCo's own energy does (to 1e-12)."""
    kind, model, _, _ = arm
    residual = {}
    for dt in (2e-3, 1e-3):
        m = mujoco.MjModel.from_xml_path(str(kind.mjcf))
        m.opt.timestep = dt
        m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
        d = mujoco.MjData(m)
        rng = np.random.default_rng(14)
        d.qpos[:], d.qvel[:] = rng.uniform(-1, 1, kind.P), rng.normal(size=kind.P)
        mujoco.mj_forward(m, d)
        amp, w = rng.uniform(0.5, 2.0, kind.P), rng.uniform(1.0, 4.0, kind.P)

        def energy(q: np.ndarray, v: np.ndarray) -> float:
            return float(0.5 * v @ model.mass_matrix(q)[0] @ v + pin.computePotentialEnergy(model.pin_model,
                                                                                           model.pin_data, q))

        q, v, mj0 = d.qpos.copy(), d.qvel.copy(), float(d.energy.sum())
        E0, work, scale = energy(q, v), 0.0, 0.0
        for k in range(int(round(3.0 / dt))):
            tau = amp * np.sin(w * k * dt)
            d.ctrl[:] = tau
            mujoco.mj_step(m, d)
            q1, v1 = d.qpos.copy(), d.qvel.copy()
            pushed = tau @ (q1 - q)
            lost = 0.5 * dt * (model.friction(v)[0] @ v + model.friction(v1)[0] @ v1)
            work, scale = work + pushed - lost, scale + abs(pushed) + lost
            q, v = q1, v1
        mujoco.mj_forward(m, d)
        residual[dt] = abs(energy(q, v) - E0 - work) / scale
        assert abs((energy(q, v) - E0) - (d.energy.sum() - mj0)) < 1e-12 * scale
    ratio = residual[2e-3] / residual[1e-3]
    record_property("max_err", residual[1e-3])
    record_property("ratio", ratio)
    assert residual[1e-3] < 2e-6 and 3.5 < ratio < 4.5


def test_regressor_rank_and_base_parameters(record_property):
    """The parameters the joints feel: the regressor's rank over random arguments. The planar arm has the
    textbook count, 9 of its 24: six inertial base parameters (the upper arm's I_yy with the forearm's mass
    and the shoulder's armature folded in, its two in-plane first moments; the forearm's I_yy and in-plane first
    moments), the elbow's armature and both dampings; the spatial arm 19 of its 36. The rank does not change
    with more samples or another seed, and moving theta along the null space changes no torque."""
    for name, rank in (("arm2.xml", 9), ("arm3.xml", 19)):
        model = ChainKind(name).model()
        found = model.identifiability(np.random.default_rng(15))
        again = model.identifiability(np.random.default_rng(16), samples=256)
        record_property(f"rank_{name}", found.rank)
        assert found.rank == again.rank == rank and len(found.independent) == rank
        if name == "arm2.xml":
            assert "upper.m" in found.unused and "fore.Ixx" in found.unused  # the plane's normal axis
            assert {"elbow.armature", "shoulder.damping", "elbow.damping", "fore.Iyy"} <= set(found.independent)
        a, b, c, d = _states(np.random.default_rng(17), model.P, 64)
        W = model.regressor(a, b, c, d).reshape(-1, model.Q)
        null = np.linalg.svd(W)[2][rank:]  # the directions no torque depends on
        shifted = model.theta + null.T @ np.random.default_rng(18).normal(size=len(null))
        assert _rel(model.regressor(a, b, c, d) @ shifted, model.regressor(a, b, c, d) @ model.theta) < 1e-12


def test_perturbed_estimates_are_rigid_bodies_and_not_the_truth():
    """``perturbed``: every body's inertia about its centre of mass stays positive definite, the mass matrix
    with the estimate too; the estimate differs from the truth by up to the spread and kappa is above 1."""
    model = ChainKind("arm3.xml").model()
    rng = np.random.default_rng(19)
    theta_hat = np.stack([model.perturbed(0.5, rng) for _ in range(6)])
    for th in theta_hat:
        for k in range(len(model.body_names)):
            body = pin.Inertia.FromDynamicParameters(th[10 * k:10 * k + 10])
            assert np.linalg.eigvalsh(body.inertia)[0] > 0.0
    scaled = np.r_[np.arange(0, 10 * len(model.body_names), 10), np.arange(10 * len(model.body_names), model.Q)]
    ratio = theta_hat[:, scaled] / model.theta_true[scaled]  # masses, armatures, dampings: scaled by 1 + u
    assert np.all(np.abs(ratio - 1.0) < 0.5) and np.abs(ratio - 1.0).max() > 0.3
    assert not np.any(theta_hat[:, model.theta_true != 0] == model.theta_true[model.theta_true != 0])
    q = rng.uniform(-np.pi, np.pi, size=(32, 3))
    assert np.all(np.linalg.eigvalsh(mass_matrix_of(model, q, theta_hat[0]))[:, 0] > 0.0)
    np.testing.assert_allclose(mass_matrix_of(model, q, model.theta_true), model.mass_matrix(q), rtol=1e-12, atol=1e-15)
    assert kappa(model, model.theta_true, theta_hat, q) > 1.0
    assert kappa(model, model.theta_true, model.theta_true, q) == pytest.approx(1.0, rel=1e-12)


def test_bad_models_are_refused(tmp_path):
    """A missing file, a free or ball joint, and wrong parameters are ModelErrors naming the problem."""
    with pytest.raises(ModelError, match="does not exist"):
        ChainKind("no_such_arm.xml")
    free = tmp_path / "free.xml"
    free.write_text('<mujoco><worldbody><body name="arm"><freejoint/><geom size="0.1"/></body></worldbody></mujoco>')
    with pytest.raises(ModelError, match="hinge and slide joints only"):
        ChainKind(free)
    with pytest.raises(ModelError, match="expected 24 finite parameters"):
        ChainKind("arm2.xml").model(np.ones(23))
