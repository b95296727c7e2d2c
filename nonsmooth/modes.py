"""Casting a law onto one step, classifying solutions into modes, and the mode policy.

At every step the engine has ``y = q + W λ`` with ``λ ∈ Φ(y)``. With the law's
normal form (sign ``s``, bounds ``[lb, ub]``, static interval ``[lb_s, ub_s]``,
see :mod:`nonsmooth.laws`) this is the box VI of :mod:`nonsmooth.onestep` with::

    M = diag(s) W,     q_box = diag(s) q,     z = λ,     w = diag(s) y

(relay components, ``s = −1``: ``y ∈ N_[lb,ub](λ)`` ⇔ ``−w ∈ N_[lb,ub](z)``;
complementarity, ``s = +1``: ``−y ∈ N_[lb,ub](λ)``). A static interval larger
than ``[lb, ub]`` (Stiction) adds, per component, the branch ``w_i = 0`` with
``z_i ∈ [lb_s, ub_s]`` to the branches ``z_i = lb_i, w_i ≥ 0`` and
``z_i = ub_i, w_i ≤ 0``: a non-monotone problem with possibly several solutions.

Mode of a component: :data:`~nonsmooth.results.MODE_INTERIOR` when ``w_i = 0``
(to rounding: sliding, stuck, in contact), else :data:`MODE_LOWER` (``w_i > 0``,
``λ_i = lb_i``) or :data:`MODE_UPPER` (``w_i < 0``, ``λ_i = ub_i``).

**Mode policy** for steps with several solutions (documented default): keep the
previous step's mode vector if one solution has it (a stuck body stays stuck
until its static interval is exceeded; a slipping one keeps slipping while it
can); otherwise take the solution with the fewest components changing mode,
ties broken in favour of more interior (stuck) components, then of the smallest
change of ``λ``. The step is flagged *ambiguous* in the result.

The policy, the classification and the residual are implemented once, in
:mod:`nonsmooth.methods.kernels` (:func:`~nonsmooth.methods.kernels.select`,
:func:`~nonsmooth.methods.kernels.modes_of`,
:func:`~nonsmooth.methods.kernels.residual_from`), and used by both step loops.
"""

from __future__ import annotations

#: ``|w_i| ≤ ZERO_TOL (1 + ‖q‖∞)`` counts as ``w_i = 0`` (shared with the compiled loops; in a run,
#: ``ZERO_TOL (scale + ‖q‖∞)`` with ``simulate(scale=)``: :func:`nonsmooth.methods.kernels.problem_size`).
ZERO_TOL = 1e-11
