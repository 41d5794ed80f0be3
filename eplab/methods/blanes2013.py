"""Blanes, Casas, Farres, Laskar, Makazaga & Murua's ABA(8,6,4) and ABA(10,6,4) for H = A + eps B.

Global error O(eps h^s + eps^2 h^n + eps^3 h^m) for (s, n, m), and of order 4 for any eps;
B = H^1 + H^2 in the chi/chi* form (eplab.methods.base). Some A steps are negative: fine for
rotations.

S. Blanes, F. Casas, A. Farres, J. Laskar, J. Makazaga & A. Murua, Appl. Numer. Math. 68
(2013) 58, Table 3. Digits as in REBOUND, src/integrator_saba.c (hannorein/rebound @ 6c44115),
first halves of the palindromes.
"""

from eplab.methods.base import Composition, chi_splitting, palindrome

ABA864_A = (0.0711334264982231177779387300061549964174, 0.241153427956640098736487795326289649618,
            0.521411761772814789212136078067994229991, -0.333698616227678005726562603400438876027)  # fmt: skip
ABA864_B = (0.183083687472197221961703757166430291072, 0.310782859898574869507522291054262796375,
            -0.0265646185119588006972121379164987592663, 0.0653961422823734184559721793911134363710)  # fmt: skip
ABA1064_A = (0.03809449742241219545697532230863756534060, 0.1452987161169137492940200726606637497442,
             0.2076276957255412507162056113249882065158, 0.4359097036515261592231548624010651844006,
             -0.6538612258327867093807117373907094120024)  # fmt: skip
ABA1064_B = (0.09585888083707521061077150377145884776921, 0.2044461531429987806805077839164344779763,
             0.2170703479789911017143385924306336714532, -0.01737538195906509300561788011852699719871)  # fmt: skip



def aba(eps_orders: tuple[int, int, int], a_half: tuple, b_half: tuple) -> Composition:
    """ABA(s, n, m) from the first halves of its A and B steps (B has one stage fewer)."""
    s, n, m = eps_orders
    stages = 2 * len(b_half) - (len(a_half) == len(b_half))
    return Composition(
        name=f"aba{s}{n}{m}",
        order=4,
        flows=chi_splitting(palindrome(a_half, stages + 1), palindrome(b_half, stages)),
        source=f"Blanes et al. (2013) ABA({s},{n},{m}), {stages} B stages",
        eps_orders=eps_orders,
    )


ABA864 = aba((8, 6, 4), ABA864_A, ABA864_B)
ABA1064 = aba((10, 6, 4), ABA1064_A, ABA1064_B)
