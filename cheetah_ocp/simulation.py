"""Numeric simulation with Pinocchio, the ground truth for the dynamics.

The optimisers work on the 10-dimensional falling-cat state; here trajectories are
lifted to the full 7-DoF coordinates (root x, z from the free-falling centre of
mass), rolled out with ``pinocchio.aba`` and RK4, and analysed (centroidal
angular momentum of the trunk and of the legs).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from cheetah_ocp.checks import check_count, check_positive, checked_array
from cheetah_ocp.exceptions import ProblemError
from cheetah_ocp.model import PlanarModel


def _relative_configuration(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root at the origin and at rest: (q, v) of the 7-DoF model for a 10-state x."""
    return np.concatenate([[0.0, 0.0, x[0]], x[2:6]]), np.concatenate([[0.0, 0.0, x[1]], x[6:10]])


def full_trajectory(model: PlanarModel, xs: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lift 10-state trajectories to the full coordinates of the sagittal model.

    The centre of mass falls freely from the origin, at rest at t = 0; the root
    position and velocity follow from it and the shape.

    Args:
        model: the sagittal model.
        xs: states (K, 10) [rad, rad/s].
        t: times (K,) [s], from 0.

    Returns:
        q (K, 7) and v (K, 7): ``[x, z, pitch, joints]`` [m, rad] and their rates.

    Raises:
        ProblemError: ``xs`` is not an array of real numbers of that shape (NaN lifts to NaN:
            a diverged solve's), ``t`` not one of finite times from 0.
    """
    xs = checked_array("xs", xs, (None, 10), ProblemError, finite=False)
    t = checked_array("t", t, (len(xs),), ProblemError)
    if np.any(t < 0):
        raise ProblemError(f"t must be times from 0 s, got {t.min():g} s")
    m, data = model.model, model.model.createData()
    g = np.array([m.gravity.linear[0], m.gravity.linear[2]])
    qs, vs = np.empty((len(xs), m.nq)), np.empty((len(xs), m.nv))
    for k, (x, tk) in enumerate(zip(xs, t, strict=True)):
        q, v = _relative_configuration(x)
        pin.centerOfMass(m, data, q, v)
        com_rel, vcom_rel = data.com[0][[0, 2]], data.vcom[0][[0, 2]]
        q[:2] = 0.5 * g * tk**2 - com_rel
        v[:2] = g * tk - vcom_rel
        qs[k], vs[k] = q, v
    return qs, vs


def rollout(model: PlanarModel, q0: np.ndarray, v0: np.ndarray, us: np.ndarray,
            dt: float, substeps: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the full model with ``pinocchio.aba`` and RK4, torques held per step.

    Args:
        model: the sagittal model.
        q0, v0: initial configuration and velocity (7,) [m, rad, m/s, rad/s].
        us: pair torques (N, 4) [N m], one column per sagittal joint (the root is unactuated).
        dt: step [s].
        substeps: RK4 steps of ``dt / substeps`` per step, the torque held over them (1: the
            optimiser's own discretisation; more: closer to the continuous dynamics).

    Returns:
        q (N+1, 7) and v (N+1, 7), at the N+1 step boundaries.

    Raises:
        ProblemError: model is not a PlanarModel; q0, v0 or us not finite real numbers of
            those shapes (nq, nv and n_joints of the model); dt not a positive finite number;
            substeps not an integer >= 1.
    """
    if not isinstance(model, PlanarModel):
        raise ProblemError(f"model must be a PlanarModel, got {type(model).__name__}")
    m, data = model.model, model.model.createData()
    nv = m.nv
    n_root = nv - model.n_joints
    q0 = checked_array("q0", q0, (m.nq,), ProblemError)
    v0 = checked_array("v0", v0, (nv,), ProblemError)
    us = checked_array("us", us, (None, model.n_joints), ProblemError)
    check_positive(ProblemError, dt=dt)
    check_count("substeps", substeps, minimum=1, error=ProblemError)
    h = dt / substeps

    def deriv(q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return v, pin.aba(m, data, q, v, tau)

    qs, vs = np.empty((len(us) + 1, m.nq)), np.empty((len(us) + 1, nv))
    qs[0], vs[0] = q0, v0
    for k, u in enumerate(us):
        tau = np.concatenate([np.zeros(n_root), u])
        q, v = qs[k], vs[k]
        for _ in range(substeps):
            k1q, k1v = deriv(q, v, tau)
            k2q, k2v = deriv(pin.integrate(m, q, 0.5 * h * k1q), v + 0.5 * h * k1v, tau)
            k3q, k3v = deriv(pin.integrate(m, q, 0.5 * h * k2q), v + 0.5 * h * k2v, tau)
            k4q, k4v = deriv(pin.integrate(m, q, h * k3q), v + h * k3v, tau)
            q, v = (pin.integrate(m, q, h / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)),
                    v + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v))
        qs[k + 1], vs[k + 1] = q, v
    return qs, vs


def total_angular_momentum(model: PlanarModel, qs: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """Angular momentum about the COM (y component) [kg m^2/s] of the whole robot, (K,): Pinocchio's centroidal.

    ``qs`` (K, nq) and ``vs`` (K, nv) as ``full_trajectory`` returns them; a ProblemError when
    they are not arrays of real numbers of those shapes.
    """
    qs, vs = _checked_motion(model, qs, vs)
    m, data = model.model, model.model.createData()
    return np.array([pin.computeCentroidalMomentum(m, data, q, v).angular[1] for q, v in zip(qs, vs, strict=True)])


def angular_momentum(model: PlanarModel, qs: np.ndarray, vs: np.ndarray) -> dict[str, np.ndarray]:
    """Angular momentum about the COM (y component) [kg m^2/s] of trunk, legs, and in all.

    The trunk is the sagittal model's root body, which holds the locked ab/ad links (2.16 of
    its 5.46 kg); the legs are the thighs and lower legs with their boots. The rotors' own spin
    is not in the model (their armature is: ``docs/conventions.md``).

    Returns:
        ``{"trunk", "legs", "total"}``, each of shape (K,); ``total`` is
        ``total_angular_momentum`` and equals trunk + legs.
    """
    qs, vs = _checked_motion(model, qs, vs)
    m, data = model.model, model.model.createData()
    trunk, total = np.empty(len(qs)), total_angular_momentum(model, qs, vs)
    for k, (q, v) in enumerate(zip(qs, vs, strict=True)):
        pin.forwardKinematics(m, data, q, v)
        com = pin.centerOfMass(m, data, q, v)
        h = data.oMi[1].act(m.inertias[1] * data.v[1])
        trunk[k] = (h.angular - np.cross(com, h.linear))[1]
    return {"trunk": trunk, "legs": total - trunk, "total": total}


def _checked_motion(model: PlanarModel, qs: object, vs: object) -> tuple[np.ndarray, np.ndarray]:
    """Configurations (K, nq) and velocities (K, nv) of the model, checked (``checks.checked_array``)."""
    qs = checked_array("qs", qs, (None, model.model.nq), ProblemError, finite=False)
    return qs, checked_array("vs", vs, (len(qs), model.model.nv), ProblemError, finite=False)
