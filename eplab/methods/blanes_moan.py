"""Blanes & Moan's BM4 (S6, order 4) and BM6 (S10, order 6): ABA splittings for any H = A + B.

Here A = H2 (rotations) and B = H^1 + H^2 in the chi/chi* form (eplab.methods.base), which
keeps the order with three parts.

S. Blanes & P. C. Moan, J. Comput. Appl. Math. 142 (2002) 313, Table 2 (S6) and Table 3 (S10);
the same digits as pyhamsys (cchandre/pyhamsys @ 47ed4d9).
The last a and b of each half are fixed by consistency: sum a = sum b = 1.
"""

from eplab.methods.base import Composition, chi_splitting, palindrome

BM4_A = (0.0792036964311957, 0.353172906049774, -0.0420650803577195)
BM4_B = (0.209515106613362, -0.143851773179818)
BM6_A = (0.0502627644003922, 0.413514300428344, 0.0450798897943977, -0.188054853819569, 0.541960678450780)
BM6_B = (0.148816447901042, -0.132385865767784, 0.067307604692185, 0.432666402578175)


def blanes_moan(name: str, order: int, a: tuple, b: tuple) -> Composition:
    a_half = (*a, 1.0 - 2.0 * sum(a))
    b_half = (*b, 0.5 - sum(b))
    return Composition(
        name=name,
        order=order,
        flows=chi_splitting(palindrome(a_half, 2 * len(a_half) - 1), palindrome(b_half, 2 * len(b_half))),
        source=f"Blanes & Moan (2002) {'S6' if order == 4 else 'S10'}, {2 * len(b_half)} B stages",
    )


BM4 = blanes_moan("bm4", 4, BM4_A, BM4_B)
BM6 = blanes_moan("bm6", 6, BM6_A, BM6_B)
