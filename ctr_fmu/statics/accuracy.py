"""How accurate is an equilibrium? A refined solve warm-started from it (docs/discretisation.md,
section 5).

:func:`discretisation_error` re-solves the same state with a finer discretisation and reports the
differences as the error estimate of the coarse one:

* ``refine="order"`` (the default): every section's basis order + 1, its grid following the order
  (docs/discretisation.md section 3). The coarse strain embeds exactly in the finer basis (same
  centres and scales), so the warm start is the coarse solution itself. This sees both parts of
  the error, the truncation of the strain basis and the grid; it is the better indicator
  (section 5 measures both against the Cosserat reference).
* ``refine="steps"``: the same bases on twice the steps. It sees only the grid error, so it
  underestimates whenever the basis truncation dominates (orders 1-3 on the Table I robot).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._kernels.layout import model_arrays
from ..errors import InvalidInputError
from ..model.grid import minimum_steps
from ..model.robot import MAX_BASIS_ORDER, MAX_STEPS, Robot
from .equilibrium import Equilibrium
from .forward import forward

__all__ = ["DiscretisationError", "discretisation_error", "refined_robot", "embed_shape", "smooth_precurvature",
           "REFINEMENTS"]

REFINEMENTS = ("order", "steps")


@dataclass(frozen=True)
class DiscretisationError:
    """Estimated discretisation error of an equilibrium: ``|refined - eq|`` (SI units).

    ``tip_position_m`` is the distance between the tip positions (m), ``tau_D_N`` the insertion
    force differences ``|d tau_D1|, |d tau_D2|`` (N), ``tau_a_Nm`` the base torque differences (N m).
    ``refined`` is the finer equilibrium and ``converged`` whether its solve converged (when it
    did not, the figures are not an estimate). ``refinement`` is ``"order"`` or ``"steps"``.
    ``smooth_precurvature`` is False when a tube's precurvature jumps or kinks where its straight
    proximal part ends: the strain then has a kink inside a section, polynomial bases converge
    slowly and not monotonically, and the estimate is no more than an order of magnitude
    (docs/discretisation.md section 5); the factor-3 agreement is measured for smooth ones.
    """

    tip_position_m: float
    tau_D_N: np.ndarray
    tau_a_Nm: np.ndarray
    refined: Equilibrium
    converged: bool
    refinement: str
    smooth_precurvature: bool

    @property
    def message(self) -> str:
        """The refined solve's message (why it failed, when it did)."""
        return self.refined.message

    @property
    def tau_b(self) -> np.ndarray:
        """The four base-load differences in the order of ``Equilibrium.tau_b`` (N, N, N m, N m)."""
        return np.concatenate([self.tau_D_N, self.tau_a_Nm])

    def to_dict(self) -> dict:
        """Plain, unit-suffixed summary."""
        return {"tip_position_m": self.tip_position_m, "tau_D_N": self.tau_D_N.tolist(),
                "tau_a_Nm": self.tau_a_Nm.tolist(), "converged": self.converged, "refinement": self.refinement,
                "smooth_precurvature": self.smooth_precurvature,
                "refined_basis_order": list(self.refined.robot.discretisation.basis_order),
                "refined_steps": list(self.refined.robot.discretisation.steps)}


def refined_robot(robot: Robot, refine: str = "order") -> Robot:
    """The finer discretisation of :func:`discretisation_error` (module docstring)."""
    d = robot.discretisation
    if refine == "order":
        order = tuple(k + 1 for k in d.basis_order)
        if max(order) > MAX_BASIS_ORDER:
            raise InvalidInputError("refine", refine, f"'steps' for a robot at the highest basis order {MAX_BASIS_ORDER}")
        if d.steps_follow_order:
            return robot.with_discretisation(basis_order=order)
        return robot.with_discretisation(basis_order=order,
                                         steps=tuple(max(n, minimum_steps(k)) for n, k in zip(d.steps, order)))
    if refine == "steps":
        steps = tuple(2 * n for n in d.steps)
        if max(steps) > MAX_STEPS:
            raise InvalidInputError("refine", refine, f"'order' for a robot with more than {MAX_STEPS // 2} steps in a section")
        return robot.with_discretisation(steps=steps)
    raise InvalidInputError("refine", refine, f"one of {REFINEMENTS}")


def embed_shape(q_s: np.ndarray, coarse: Robot, fine: Robot) -> np.ndarray:
    """Shape coordinates of ``coarse`` written in ``fine``'s bases (orders not lower, same basis
    family and nominal insertion): each mode's coefficients padded with zeros, the same strain."""
    a, b = model_arrays(coarse), model_arrays(fine)
    mc = [k + 1 for k in coarse.discretisation.basis_order]
    mf = [k + 1 for k in fine.discretisation.basis_order]
    nb = b.n_act
    out = np.zeros(b.nq - nb)
    for blk, (sa, sb) in enumerate(zip(a.block_slices, b.block_slices)):
        s = b.block_sections[blk]
        for mode in range(b.block_widths[blk]):
            src = sa.start - nb + mode * mc[s]
            dst = sb.start - nb + mode * mf[s]
            out[dst:dst + mc[s]] = q_s[src:src + mc[s]]
    return out


def discretisation_error(eq: Equilibrium, refine: str = "order", **solver) -> DiscretisationError:
    """Estimate the discretisation error of a converged ``eq`` by a refined solve warm-started from
    it (docs/discretisation.md section 5). ``solver`` keywords (``tol``, ``max_iter``,
    ``max_time``) go to :func:`~ctr_fmu.statics.forward.forward`."""
    if not isinstance(eq, Equilibrium):
        raise InvalidInputError("eq", type(eq).__name__, "a ctr_fmu.Equilibrium")
    if not eq.converged:
        raise InvalidInputError("eq", eq.message, "a converged Equilibrium (a failed solve has no discretisation error)")
    fine = refined_robot(eq.robot, refine)
    guess = embed_shape(eq.q_s, eq.robot, fine)
    gravity = eq.gravity if np.any(eq.gravity) else None
    ref = forward(fine, eq.q_b, eq.tip_force, frame=eq.frame, variant=eq.variant, gravity=gravity, guess=guess, **solver)
    dt = np.abs(ref.tau_b - eq.tau_b)
    n = eq.robot.n_tubes
    return DiscretisationError(tip_position_m=float(np.linalg.norm(ref.tip_position - eq.tip_position)),
                               tau_D_N=dt[:n], tau_a_Nm=dt[n:], refined=ref, converged=bool(ref.converged),
                               refinement=refine, smooth_precurvature=smooth_precurvature(eq.robot))


def smooth_precurvature(robot: Robot) -> bool:
    """True unless a tube has a straight proximal part followed by a non-zero precurvature (the
    polynomial ``kappa`` starts at ``straight_length``: a jump, or a kink of the bending strain)."""
    return not any(t.precurvature.straight_length > 0.0 and any(c != 0.0 for c in t.precurvature.coefficients)
                   for t in robot.tubes)
