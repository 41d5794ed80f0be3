"""eplab: a numerical laboratory for Hamiltonian systems near resonance, the elastic pendulum first.

The public API (eplab.api), loaded on first use so that `import eplab` stays cheap:

    run(recipe, **overrides) -> Result        a study, as `eplab run` runs it
    integrate(method, x0, t_end, ...)         one orbit or an ensemble
    section(method, points, returns, ...)     the section map's returns
    resonance_domain(resonance, eps, ...)     d_eps of one resonance at one eps
    chaos(method, points, t_end, ...)         MEGNO, FLI, Lyapunov exponent of section points
    paper_model(resonance, eps, degree)       a truncated Model
    model(H, q, p, ...)                       a system from its Hamiltonian, for every call above
    EplabError                                what bad input raises, with a one-line message
"""

__version__ = "0.1.0"
__all__ = ["EplabError", "Orbit", "Result", "chaos", "integrate", "model", "paper_model", "resonance_domain", "run",
           "section"]


def __getattr__(name: str):
    if name == "EplabError":
        from eplab.errors import EplabError

        return EplabError
    if name in __all__:
        from eplab import api

        return getattr(api, name)
    raise AttributeError(f"module 'eplab' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *__all__])
