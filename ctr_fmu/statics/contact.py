"""The forward problem with a model-based tip force (seed IV-B): the tip force is the environment's
reaction at the tip position, ``F = f_env(r_tip(q))`` (spatial frame), so it depends on the shape.

Unknowns ``y = (q_s, F)``, equations ``R_s(q_s, F) = 0`` and ``F - f_env(r_tip(q_s)) = 0``: a square
system solved by Newton's method with the exact Jacobian

    [[A_s, B_s], [-(df/dr) R_tip J_tip,lin,s, I]],

and, if that fails, by continuation in a factor scaling the environment's force field.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import InvalidInputError, check_solver_limits
from ..model.environment import SoftSphere
from ..model.robot import Robot, validate_q_b
from . import newton
from .equilibrium import Equilibrium
from .forward import forward
from .solve import TOL, gravity_key, make_equilibrium, static_model, time_left

__all__ = ["contact_stiffness_margin", "forward_in_contact", "sphere_force_jacobian", "tip_compliance"]


def sphere_force_jacobian(sphere, tip) -> np.ndarray:
    """``d F / d r`` (3 x 3, N/m) of the radial field of eq. (20) at ``tip``."""
    r = np.asarray(tip, dtype=float) - np.asarray(sphere.centre)
    D = float(np.linalg.norm(r))
    if D >= sphere.radius or D == 0.0:
        return np.zeros((3, 3))
    n = r / D
    s = sphere.radius - D
    P = sphere.field(s)
    dP = sum(i * a * s ** (i - 1) for i, a in enumerate(sphere.coefficients, start=1))
    return -dP * np.outer(n, n) + P / D * (np.eye(3) - np.outer(n, n))


def tip_compliance(eq: Equilibrium) -> np.ndarray:
    """``d r_tip / d F`` (3 x 3, m/N) at a spatial-frame equilibrium, q_b fixed: by the implicit
    function theorem on the shape rows, ``-R_tip J_tip,lin,s A_s^-1 B_s`` with ``A_s = dR_s/dq_s``
    and ``B_s = dR_s/dF``."""
    if eq.frame != "spatial":
        raise InvalidInputError("eq.frame", eq.frame, "'spatial' (a dead tip force)")
    model = static_model(eq.robot, "spatial", eq.variant, gravity_key(eq.gravity if eq.gravity.any() else None))
    ev = model.evaluate(eq.q, eq.tip_force)
    nb = model.n_act
    A = model.jacobian(eq.q, eq.tip_force, model.shape_cols)[nb:]
    B = model.force_jacobian(ev)[nb:]
    return -(ev.g_tip[:3, :3] @ ev.J_tip[3:, nb:]) @ np.linalg.solve(A, B)


def contact_stiffness_margin(eq: Equilibrium, sphere) -> float:
    """Smallest eigenvalue (N/m) of ``K = C^-1 - dF/dr``, the tip stiffness of robot and sphere
    together (``C``: :func:`tip_compliance`; ``dF/dr``: :func:`sphere_force_jacobian`).

    The radial field is conservative (``F = -grad V``), so the contact equilibrium is statically
    stable iff the Hessian of the total potential is positive definite, i.e. (the robot alone being
    stable) iff ``K`` is: negative means a tip displacement is amplified and the tip slips over the
    frictionless sphere. The field's tangential part ``P / D`` is destabilising: pressing ``F_n``
    on a sphere needs a lateral robot tip stiffness above ``F_n / D`` in every tangential direction.
    """
    K = np.linalg.inv(tip_compliance(eq)) - sphere_force_jacobian(sphere, eq.tip_position)
    return float(np.linalg.eigvalsh(0.5 * (K + K.T))[0])


def forward_in_contact(robot: Robot, q_b, sphere, *, guess=None, variant: str = "energy", gravity=None,
                       tol: float = TOL, max_iter: int = 50, max_time: float = 30.0) -> Equilibrium:
    """Equilibrium of the robot at ``q_b`` pressing on ``sphere`` (a :class:`~ctr_fmu.model.environment.SoftSphere`).

    The returned equilibrium's ``tip_force`` is the contact force in the spatial frame. ``guess``:
    an :class:`Equilibrium` of the same robot (its shape, and its tip force if spatial, start
    Newton: contact equilibria are not unique, the guess selects the branch) or None (the free
    equilibrium). ``max_time`` (s) bounds the whole call.
    """
    q_b = validate_q_b(robot, q_b)
    if not isinstance(sphere, SoftSphere):
        raise InvalidInputError("sphere", type(sphere).__name__, "a ctr_fmu.model.environment.SoftSphere")
    if guess is not None and not (isinstance(guess, Equilibrium) and guess.robot == robot):
        raise InvalidInputError("guess", type(guess).__name__, "None or an Equilibrium of the same robot")
    check_solver_limits(tol, max_iter, max_time)
    model = static_model(robot, "spatial", variant, gravity_key(gravity))  # compiles first if need be
    deadline = time.perf_counter() + max_time
    EI = robot.stiffness_scale
    nb = model.n_act
    n = model.nq - nb
    if guess is not None:
        start = guess if guess.frame == "spatial" else forward(robot, q_b, np.zeros(3), frame="spatial",
                                                               guess=guess, variant=variant, gravity=gravity,
                                                               max_time=max_time)
        y0 = np.concatenate([start.q_s, start.tip_force if guess.frame == "spatial" else np.zeros(3)])
    else:
        start = forward(robot, q_b, np.zeros(3), frame="spatial", variant=variant, gravity=gravity, max_time=max_time)
        y0 = np.concatenate([start.q_s, np.zeros(3)])

    def solve(lam, y_init):
        def fun(y):
            q = np.concatenate([q_b, y[:n]])
            ev = model.evaluate(q, y[n:])
            return np.concatenate([ev.R[nb:] / EI, y[n:] - lam * sphere.force(ev.g_tip[:3, 3])])

        def jac(y):
            q = np.concatenate([q_b, y[:n]])
            ev = model.evaluate(q, y[n:])
            A = model.jacobian(q, y[n:], model.shape_cols)[nb:]
            B = model.force_jacobian(ev)[nb:]
            Jr = ev.g_tip[:3, :3] @ ev.J_tip[3:, nb:]
            dF = lam * sphere_force_jacobian(sphere, ev.g_tip[:3, 3])
            return np.block([[A / EI, B / EI], [-dF @ Jr, np.eye(3)]])

        return newton.solve(fun, jac, y_init, scale=1.0, tol=tol, max_iter=max_iter,
                            max_time=time_left(deadline), time_limit=max_time)

    r = solve(1.0, y0)
    total = r.iterations
    if not r.converged:  # continuation in the stiffness of the environment
        lam, y, step = 0.0, y0, 0.25
        while lam < 1.0 and step >= 1.0 / 1024:
            t = min(1.0, lam + step)
            r = solve(t, y)
            total += r.iterations
            if r.converged:
                lam, y, step = t, r.x, min(2 * step, 1.0)
            else:
                step *= 0.25
    q_s, F = r.x[:n], r.x[n:]
    ev = model.evaluate(np.concatenate([q_b, q_s]), F)
    msg = r.message if r.converged else f"contact equilibrium not found: {r.message}"
    return make_equilibrium(model, q_b, q_s, F, ev, r.converged, r.norm, total, msg)
