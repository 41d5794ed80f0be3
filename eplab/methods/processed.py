"""Processed splittings for near-integrable systems: a kernel K stepped, a processor P applied
once at the start and undone at every output.

The output after n steps is P^-1 K^n P (x0): the kernel's error terms that a change of
variables removes cost nothing, so a cheap kernel reaches a high effective order. Blanes, Casas
& Ros give kernels and processors for H = A + eps B whose effective error is
O(eps h^p + eps^2 h^q + eps^3 h^r), written (p, q, r):

- S. Blanes, F. Casas & J. Ros, "Symplectic integration with processing: a general study",
  SIAM J. Sci. Comput. 21 (1999) 711;
- S. Blanes, F. Casas & J. Ros, "Processing symplectic methods for near-integrable Hamiltonian
  systems", Celest. Mech. Dyn. Astron. 77 (2000) 17.

PLF7_6_4 is the (7, 6, 4) method with a symmetric ABABABA kernel of three kicks. Its
coefficients are those REBOUND runs (src/integrator_eos.c at hannorein/rebound 6c44115, the
embedded operator splitting of H. Rein, MNRAS 492 (2020) 5413). Its processor is six drifts
each followed by a kick, P = prod_i exp(y_i h B) exp(z_i h A), and REBOUND undoes it with the
same flows reversed at negated times. tests/test_methods.py measures its effective orders.

A run keeps the kernel's variables. Samples, the energy watch and the final state are taken
through P^-1, each a product of twelve exact flows. Section crossings are not searched for:
they would need the crossing search on P^-1 of the kernel's partial steps.
"""

from __future__ import annotations

from dataclasses import dataclass

from eplab.methods.base import B_STEP, fixed_entry, merged, splitting


@dataclass(frozen=True)
class Processed:
    """A kernel composition with its processor P, both as flows ((part, fraction of h), ...)."""

    name: str
    order: int  # the effective order in h at fixed eps, the smallest of (p, q, r)
    flows: tuple[tuple[str, float], ...]  # the kernel, stepped as a composition's flows are
    processor: tuple[tuple[str, float], ...]  # P, applied to the start state
    source: str
    eps_orders: tuple[int, ...] = ()
    family: str = "processed"
    adaptive: bool = False

    unit = "compositions"  # the kernel and P are flows of the splitting's parts
    self_stepping = False

    @property
    def table_flows(self) -> tuple[tuple[tuple[str, float], ...], ...]:
        return (self.flows,)

    def entry(self, use: str, n: int = 1, samples: bool = False, cores: int = 1) -> str | None:
        """A composition's, but no section map: its crossings would need a search on P^-1."""
        return None if use == "returns" else fixed_entry(use, n, samples, cores, blocks=True)

    @property
    def output(self) -> tuple[tuple[str, float], ...]:
        """P^-1: P's flows in reverse at negated times (every flow is a group; a B step, a
        Strang step of H^2 and H^1, is reversible)."""
        return tuple((part, -a) for part, a in self.processor[::-1])

    @property
    def stages(self) -> int:
        """Kicks by H^1 a step of the kernel (the processor runs once per output)."""
        return sum(part == "H1" for part, _ in self.flows)


def processor(drifts, kicks) -> tuple[tuple[str, float], ...]:
    """exp(z_1 h A), then exp(y_1 h eps B), ...: a drift then a kick, in turn."""
    A = lambda z: (("H3", z),)
    B = lambda y: tuple((part, y * f) for part, f in B_STEP)
    return merged(flow for z, y in zip(drifts, kicks) for flow in (*A(z), *B(y)))


PLF764_A = (0.5600879810924619, -0.060087981092461900000)  # drifts a_1, a_2 of the kernel (a_2 twice)
PLF764_B = (1.5171479707207228, -2.0342959414414456000)  # kicks b_1, b_2, b_1
PLF764_Z = (-0.3346222298730800, 1.0975679907321640, -1.0380887460967830, 0.6234776317921379, -1.1027532063031910,
            -0.0141183222088869)  # fmt: skip
PLF764_Y = (-1.6218101180868010, 0.0061709468110142, 0.8348493592472594, -0.0511253369989315, 0.5633782670698199, -0.5)

PLF764 = Processed(
    name="plf764",
    order=4,
    flows=splitting((PLF764_A[0], PLF764_A[1], PLF764_A[1], PLF764_A[0]), (PLF764_B[0], PLF764_B[1], PLF764_B[0])),
    processor=processor(PLF764_Z, PLF764_Y),
    source="Blanes, Casas & Ros (2000) PLF(7,6,4): a processed ABABABA kernel (REBOUND's EOS coefficients)",
    eps_orders=(7, 6, 4),
)
