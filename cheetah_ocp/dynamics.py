"""CasADi expressions of rigid-body dynamics, built from a Pinocchio model.

The pip wheel of Pinocchio has no ``pinocchio.casadi``, so this module writes
the recursive algorithms (RNEA, ABA) in CasADi SX over the kinematic tree of a
``pinocchio.Model``: joint placements, spatial inertias, armature and gravity
are read from the model, nothing is derived by hand for one robot. Joints may
be revolute or prismatic about a principal or unaligned axis, or composites of
those (the planar root). Spatial vectors follow Pinocchio's order: linear part
first, then angular.

On top of that it builds the falling-cat dynamics: the 10-dimensional state
``x = [pitch, pitch rate, q (4), qdot (4)]`` with pair torques ``u`` (4), and a
fixed-step RK4 step as one compact CasADi Function that a horizon maps.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from cheetah_ocp.exceptions import ModelError
from cheetah_ocp.model import PlanarModel

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class _Dof:
    """One degree of freedom of the flattened tree."""

    parent: int  # index of the parent dof, -1 for the world
    placement: pin.SE3  # pose of this dof's frame in the parent dof's frame at q = 0
    axis: np.ndarray  # unit axis in this frame
    revolute: bool
    inertia: np.ndarray  # 6x6 spatial inertia carried by this dof's frame
    armature: float


def _elementary(joint: pin.JointModel) -> tuple[np.ndarray, bool]:
    name = joint.shortname()
    if name in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        axis = np.asarray(joint.axis, dtype=float)
        return axis / np.linalg.norm(axis), name.startswith("JointModelRevolute")
    for prefix, revolute in (("JointModelR", True), ("JointModelP", False)):
        suffix = name[len(prefix):]
        if name.startswith(prefix) and suffix in _AXES:
            return np.array(_AXES[suffix]), revolute
    raise ModelError(f"joint type {name} is not supported by the CasADi dynamics "
                     "(revolute, prismatic and their composites are)")


def _flatten(model: pin.Model) -> list[_Dof]:
    """Turn the model into a chain of one-dof joints, composites expanded."""
    dofs: list[_Dof] = []
    last_dof = {0: -1}  # pinocchio joint id -> index of its last dof
    for jid in range(1, model.njoints):
        joint = model.joints[jid].extract()
        if joint.nq != joint.nv:
            raise ModelError(f"joint '{model.names[jid]}' ({joint.shortname()}) has nq != nv; "
                             "the CasADi dynamics need Euclidean joints")
        if joint.shortname() == "JointModelComposite":
            parts = [(j.extract(), joint.jointPlacements[k]) for k, j in enumerate(joint.joints)]
        else:
            parts = [(joint, pin.SE3.Identity())]
        parent = last_dof[model.parents[jid]]
        for k, (part, inner) in enumerate(parts):
            if part.nv != 1:
                raise ModelError(f"joint '{model.names[jid]}' has a part with nv = {part.nv}; "
                                 "only one-dof parts are supported")
            axis, revolute = _elementary(part)
            placement = model.jointPlacements[jid] * inner if k == 0 else inner
            last = k == len(parts) - 1
            dofs.append(_Dof(
                parent=parent,
                placement=placement,
                axis=axis,
                revolute=revolute,
                inertia=np.asarray(model.inertias[jid].matrix()) if last else np.zeros((6, 6)),
                armature=float(model.armature[model.idx_vs[jid] + k]),
            ))
            parent = len(dofs) - 1
        last_dof[jid] = parent
    return dofs


def _skew(v):
    return ca.vertcat(
        ca.horzcat(0, -v[2], v[1]),
        ca.horzcat(v[2], 0, -v[0]),
        ca.horzcat(-v[1], v[0], 0),
    )


def _rotation(axis: np.ndarray, angle) -> ca.SX:
    """Rodrigues' rotation about a constant unit axis."""
    k = ca.DM(_skew(ca.DM(axis)))
    return ca.DM.eye(3) + ca.sin(angle) * k + (1 - ca.cos(angle)) * (k @ k)


def _motion_transform(rotation, translation):
    """6x6 matrix taking a motion vector from the parent frame to a child frame.

    The child frame has pose (rotation, translation) in the parent.
    """
    rt = rotation.T
    zero = ca.SX.zeros(3, 3)
    return ca.vertcat(ca.horzcat(rt, -rt @ _skew(translation)), ca.horzcat(zero, rt))


def _cross_motion(v, m):
    lin, ang = v[:3], v[3:]
    return ca.vertcat(ca.cross(ang, m[:3]) + ca.cross(lin, m[3:]), ca.cross(ang, m[3:]))


def _cross_force(v, f):
    lin, ang = v[:3], v[3:]
    return ca.vertcat(ca.cross(ang, f[:3]), ca.cross(ang, f[3:]) + ca.cross(lin, f[:3]))


class RigidBodyDynamics:
    """RNEA and ABA in CasADi SX over a Pinocchio model's tree.

    ``aba``, ``rnea`` and ``crba`` are CasADi Functions with the signatures of
    Pinocchio's algorithms: ``aba(q, v, tau) -> a``, ``rnea(q, v, a) -> tau``,
    ``crba(q) -> M``; q in the model's coordinates ([m], [rad]), torques [N m]
    or [N], armature included as Pinocchio includes it.
    """

    def __init__(self, model: pin.Model) -> None:
        self._dofs = _flatten(model)
        self.nv = len(self._dofs)
        self._gravity = np.concatenate([model.gravity.linear, model.gravity.angular])
        q, v, w = (ca.SX.sym(name, self.nv) for name in ("q", "v", "w"))
        self.aba = ca.Function("aba", [q, v, w], [self._aba(q, v, w, gravity=True)], ["q", "v", "tau"], ["a"])
        self.aba_free_fall = ca.Function("aba_free_fall", [q, v, w], [self._aba(q, v, w, gravity=False)],
                                         ["q", "v", "tau"], ["a"])
        self.rnea = ca.Function("rnea", [q, v, w], [self._rnea(q, v, w, gravity=True)],
                                ["q", "v", "a"], ["tau"])
        zero = ca.SX.zeros(self.nv)
        columns = [self._rnea(q, zero, ca.DM.eye(self.nv)[:, j], gravity=False) for j in range(self.nv)]
        self.crba = ca.Function("crba", [q], [ca.horzcat(*columns)], ["q"], ["M"])

    def _kinematics(self, q, v):
        """Per dof: transform from parent, motion subspace, velocity, velocity product."""
        transforms, subspaces, velocities, bias = [], [], [], []
        for i, dof in enumerate(self._dofs):
            rot0, trans0 = ca.DM(dof.placement.rotation), ca.DM(dof.placement.translation)
            axis = ca.DM(dof.axis)
            if dof.revolute:
                rotation, translation = rot0 @ _rotation(dof.axis, q[i]), trans0
                subspace = ca.vertcat(ca.DM.zeros(3), axis)
            else:
                rotation, translation = rot0, trans0 + rot0 @ axis * q[i]
                subspace = ca.vertcat(axis, ca.DM.zeros(3))
            transform = _motion_transform(rotation, translation)
            joint_velocity = subspace * v[i]
            if dof.parent < 0:
                velocity = joint_velocity
                product = ca.SX.zeros(6)
            else:
                velocity = transform @ velocities[dof.parent] + joint_velocity
                product = _cross_motion(velocity, joint_velocity)
            transforms.append(transform)
            subspaces.append(subspace)
            velocities.append(velocity)
            bias.append(product)
        return transforms, subspaces, velocities, bias

    def _base_acceleration(self, gravity: bool) -> ca.DM:
        return ca.DM(-self._gravity) if gravity else ca.DM.zeros(6)

    def _rnea(self, q, v, a, gravity: bool):
        transforms, subspaces, velocities, bias = self._kinematics(q, v)
        forces, accelerations = [], []
        for i, dof in enumerate(self._dofs):
            parent_acc = self._base_acceleration(gravity) if dof.parent < 0 else accelerations[dof.parent]
            acc = transforms[i] @ parent_acc + subspaces[i] * a[i] + bias[i]
            accelerations.append(acc)
            inertia = ca.DM(dof.inertia)
            forces.append(inertia @ acc + _cross_force(velocities[i], inertia @ velocities[i]))
        tau = [None] * self.nv
        for i in reversed(range(self.nv)):
            dof = self._dofs[i]
            tau[i] = subspaces[i].T @ forces[i] + dof.armature * a[i]
            if dof.parent >= 0:
                forces[dof.parent] = forces[dof.parent] + transforms[i].T @ forces[i]
        return ca.vertcat(*tau)

    def _aba(self, q, v, tau, gravity: bool):
        transforms, subspaces, velocities, bias = self._kinematics(q, v)
        art_inertia = [ca.SX(ca.DM(dof.inertia)) for dof in self._dofs]
        art_bias = [_cross_force(velocities[i], ca.DM(dof.inertia) @ velocities[i])
                    for i, dof in enumerate(self._dofs)]
        u_vec, d_inv, u_scalar = [None] * self.nv, [None] * self.nv, [None] * self.nv
        for i in reversed(range(self.nv)):
            dof = self._dofs[i]
            u_vec[i] = art_inertia[i] @ subspaces[i]
            d_inv[i] = 1.0 / (subspaces[i].T @ u_vec[i] + dof.armature)
            u_scalar[i] = tau[i] - subspaces[i].T @ art_bias[i]
            if dof.parent >= 0:
                reduced = art_inertia[i] - d_inv[i] * (u_vec[i] @ u_vec[i].T)
                pa = art_bias[i] + reduced @ bias[i] + u_vec[i] * (d_inv[i] * u_scalar[i])
                x = transforms[i]
                art_inertia[dof.parent] = art_inertia[dof.parent] + x.T @ reduced @ x
                art_bias[dof.parent] = art_bias[dof.parent] + x.T @ pa
        accelerations, qdd = [], [None] * self.nv
        for i, dof in enumerate(self._dofs):
            parent_acc = self._base_acceleration(gravity) if dof.parent < 0 else accelerations[dof.parent]
            acc = transforms[i] @ parent_acc + bias[i]
            qdd[i] = d_inv[i] * (u_scalar[i] - u_vec[i].T @ acc)
            accelerations.append(acc + subspaces[i] * qdd[i])
        return ca.vertcat(*qdd)


@dataclass(frozen=True, eq=False)
class FallingCatDynamics:
    """The falling-cat dynamics of a sagittal model as CasADi Functions.

    Attributes:
        f: continuous dynamics ``f(x, u) -> xdot`` with ``x = [pitch, pitch rate,
            q (4), qdot (4)]`` ([rad], [rad/s]) and pair torques ``u`` (4) [N m].
        step: one RK4 step ``step(x, u, dt) -> x_next``, dt [s].
    """

    f: ca.Function
    step: ca.Function


def falling_cat_dynamics(planar: PlanarModel) -> FallingCatDynamics:
    """Build the 10-state falling-cat dynamics and RK4 step of a sagittal model.

    In free fall the pitch and joint accelerations do not depend on the root's
    position or translational velocity (uniform gravity, Galilean invariance),
    so the state keeps only pitch, joints and their rates; they are evaluated
    with the root at the origin and at rest.

    Args:
        planar: the sagittal model.

    Returns:
        ``FallingCatDynamics`` whose ``step`` is one compact SX Function.
    """
    rigid = RigidBodyDynamics(planar.model)
    nj = planar.n_joints
    nx, nu = 2 + 2 * nj, nj
    x, u, dt = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("dt")
    pitch, pitch_rate = x[0], x[1]
    joints, rates = x[2:2 + nj], x[2 + nj:]
    del pitch  # free fall: the motion relative to the COM is independent of pitch
    q = ca.vertcat(0, 0, 0, joints)
    v = ca.vertcat(0, 0, pitch_rate, rates)
    a = rigid.aba_free_fall(q, v, ca.vertcat(0, 0, 0, u))
    xdot = ca.vertcat(pitch_rate, a[2], rates, a[3:])  # d/dt of [pitch, pitch rate, q, qdot]
    f = ca.Function("f", [x, u], [xdot], ["x", "u"], ["xdot"])
    step = ca.Function("rk4_step", [x, u, dt], [rk4(f, x, u, dt)], ["x", "u", "dt"], ["x_next"])
    return FallingCatDynamics(f=f, step=step)


def rk4(f: ca.Function, x: ca.SX | ca.MX, u: ca.SX | ca.MX, dt: float | ca.SX | ca.MX) -> ca.SX | ca.MX:
    """One classical RK4 step of ``xdot = f(x, u)`` with u held, as an SX or MX expression; dt in [s].

    With MX arguments the four evaluations stay calls of ``f``, so derivatives of
    the step are built from derivatives of ``f``: a compact graph.
    """
    k1 = f(x, u)
    k2 = f(x + 0.5 * dt * k1, u)
    k3 = f(x + 0.5 * dt * k2, u)
    k4 = f(x + dt * k3, u)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


#: Butcher tableaux ``(a, b)`` of explicit Runge-Kutta steps: stage i at ``x + dt sum_j a[i][j] k_j``.
RK4_TABLEAU = (((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)), (1 / 6, 1 / 3, 1 / 3, 1 / 6))
MIDPOINT_TABLEAU = (((), (0.5,)), (0.0, 1.0))


def explicit_rk_derivatives(f: ca.Function, x: ca.SX, u: ca.SX, lam: ca.SX, dt: float,
                            tableau: tuple = RK4_TABLEAU) -> tuple[ca.SX, ca.SX, ca.SX]:
    """An explicit Runge-Kutta step F of ``xdot = f(x, u)``, u held, with its derivatives w.r.t. z = (x, u).

    Returns SX expressions of F (nx), its Jacobian dF/dz (nx, nx + nu) and the Hessian of
    ``lam' F`` (nx + nu, nx + nu), by the chain rule through the stages: stage i evaluates
    ``k_i = f(p_i)`` at ``p_i = (x + dt sum_j a_ij k_j, u)``, whose Jacobian ``M_i = dp_i/dz``
    follows from the earlier stages' ``K_j = f_z(p_j) M_j``; ``dF/dz = [I 0] + dt sum_i b_i K_i``;
    the stages' adjoints ``w_i = d(lam' F)/dk_i = dt b_i lam + dt sum_{l > i} a_li f_x(p_l)' w_l``
    come from one reverse sweep; and, everything but f being linear, the Hessian is
    ``sum_i M_i' d2(w_i' f)(p_i) M_i``. For RK4 that is 59k instructions (with common
    subexpressions merged) against 130k for CasADi's Hessian of the composed SX step
    (157k for the MX graph of four calls of f, expanded, which the solvers used before),
    and 11 against 37 ms compiled for 500 stages against that MX graph (2026-12-17); the
    same values to rounding (tested). dt in s, x and u in the units of f.
    """
    a, b = tableau
    nx, nu = x.numel(), u.numel()
    xs, us, ws = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("w", nx)
    zs = ca.vertcat(xs, us)
    f_z = ca.Function("f_z", [xs, us], [ca.densify(ca.jacobian(f(xs, us), zs))])
    f_zz = ca.Function("f_zz", [xs, us, ws], [ca.densify(ca.hessian(ca.dot(ws, f(xs, us)), zs)[0])])
    top = ca.horzcat(ca.SX.eye(nx), ca.SX.zeros(nx, nu))  # dx/dz
    bottom = ca.horzcat(ca.SX.zeros(nu, nx), ca.SX.eye(nu))  # du/dz

    def combined(weights, terms, start):
        return start + dt * sum((weight * term for weight, term in zip(weights, terms, strict=True) if weight), 0)

    points, lifts, jacobians, ks, Ks = [], [], [], [], []
    for row in a:
        points.append(combined(row, ks, x))
        lifts.append(ca.vertcat(combined(row, Ks, top), bottom))
        jacobians.append(f_z(points[-1], u))
        ks.append(f(points[-1], u))
        Ks.append(ca.mtimes(jacobians[-1], lifts[-1]))
    adjoints = [None] * len(a)
    for i in reversed(range(len(a))):
        adjoints[i] = dt * b[i] * lam + sum((dt * a[later][i] * ca.mtimes(jacobians[later][:, :nx].T, adjoints[later])
                                             for later in range(i + 1, len(a)) if a[later][i]), 0)
    hess = sum(ca.mtimes([lift.T, f_zz(point, u, w), lift])
               for point, lift, w in zip(points, lifts, adjoints, strict=True))
    return combined(b, ks, x), combined(b, Ks, top), hess
