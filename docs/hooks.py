"""mkdocs hooks: pages whose tables are generated from the code, so that they cannot go stale.

`<!-- method-catalogue -->` in a page becomes the table of every method in `eplab.methods`.
"""

from eplab.methods import METHODS
from eplab.methods.base import Composition, RungeKutta

MARKER = "<!-- method-catalogue -->"


def _order(method) -> str:
    if getattr(method, "eps_orders", ()):
        s, n, m = method.eps_orders
        return f"O(eps h^{s} + eps^2 h^{n} + eps^3 h^{m})"
    return str(method.order)


def _stages(method) -> str:
    if isinstance(method, Composition):
        kicks = sum(1 for part, _ in method.flows if part == "H1")
        return f"{len(method.flows)} flows, {kicks} kicks"
    if isinstance(method, RungeKutta):
        return f"{method.stages} stages" + (", embedded pair" if method.adaptive else "")
    if method.family == "collocation":
        return f"{method.stages} implicit stages, iterated"
    if method.family == "taylor":
        return "its series, order and step from the tolerance"
    if method.family == "processed":
        kicks = sum(1 for part, _ in method.flows if part == "H1")
        return f"a kernel of {kicks} kicks; its processor at the start and at every output"
    if method.family == "extrapolated":
        return f"{sum(method.substeps)} steps of {method.base.name} ({', '.join(map(str, method.substeps))} substeps)"
    return "scipy's own"


def catalogue() -> str:
    rows = ["| method | family | order | per step | adaptive | source |", "|---|---|---|---|---|---|"]
    rows += [
        f"| `{m.name}` | {m.family} | {_order(m)} | {_stages(m)} | {'yes' if m.adaptive else 'no'} | {m.source} |"
        for m in METHODS.values()
    ]
    return "\n".join(rows)


def on_page_markdown(markdown: str, **_) -> str:
    return markdown.replace(MARKER, catalogue()) if MARKER in markdown else markdown
