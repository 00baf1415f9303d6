"""IF Decomposition Theorem (paper eqs. 9-11): the largest compensating forces that respect the
bounding constraint, with a certificate of global optimality per sample; for contacts that
transmit torques, the largest compensating wrenches in the wrench metric (docs/design.md,
section 10), certified alike."""

from __future__ import annotations

from dataclasses import replace

from ..columns import Column
from ..errors import MethodError
from ..grasp import layout_basis
from ..solvers.engine import BRANCH_NODES, SOLVERS, SolverState, solve_ifdt
from .base import Method, register


@register
class Ifdt(Method):
    name = "ifdt"
    summary = "IFDT: maximal compensating forces under the bounding constraint (eqs. 9-11), certified"
    defaults = {"solver": "batch", "branch_nodes": BRANCH_NODES}
    columns = (
        Column("upper_bound", "float64", "N^2", "proven upper bound on the largest |f_c|^2 (section 6.5)"),
        Column("gap", "float64", None, "relative optimality gap, 0 when the point is proven optimal"),
        Column("certified", "bool", None, "gap <= 1e-6 and the bound sound: globally optimal"),
        Column("runner_up", "float64", "N^2", "|f_c|^2 of the best local maximum in another basin"),
        Column("margin", "float64", None, "(objective - runner_up) / objective, a ratio"),
        Column("switch", "bool", None, "the optimum left the previous sample's basin"),
    )
    wrenches = True

    def concurrent(self, options):
        # the batch solver's entry kernels release the GIL (nogil, solvers/kernels/); an IPOPT
        # solver is one CasADi function per problem shape, shared by every call
        return (options.get("solver") or "batch") != "ipopt"

    def new_state(self):
        SolverState.warm_up()      # the kernels' stepping variants, loaded once per process
        return SolverState()

    def solve(self, forces, contact_positions, restart, solver="batch", branch_nodes=BRANCH_NODES, state=None):
        _check_solver(solver, state)
        return solve_ifdt(forces, contact_positions, restart, solver=solver, branch_nodes=int(branch_nodes),
                          state=state)

    def solve_wrench(self, forces, torques, contact_positions, contacts, restart, solver="batch",
                     branch_nodes=BRANCH_NODES, state=None):
        # the same problem in metric coordinates y_i = (f_i, tau_i / L), whose null space also
        # holds the contact models' constraints: the solver's kernels are those of force pads
        _check_solver(solver, state)
        basis = layout_basis(contact_positions, contacts.models, contacts.normals, contacts.length_m)
        out = solve_ifdt(contacts.metric(forces, torques), contact_positions, restart, solver=solver,
                         branch_nodes=int(branch_nodes), basis=basis, state=state)
        compensating, compensating_torques = contacts.wrenches(out.compensating)
        return replace(out, forces=forces, torques=torques, compensating=compensating,
                       compensating_torques=compensating_torques)


def _check_solver(solver: str, state) -> None:
    if solver not in SOLVERS:
        raise MethodError(f"unknown IFDT solver '{solver}'", fix=f"use one of: {', '.join(SOLVERS)}.")
    if state is not None and solver != "batch":
        raise MethodError(f"the {solver} solver cannot decompose sample by sample",
                          fix="use the batch solver (the default) for online decomposition.")
