"""sympy, imported at its first use.

A warm run of a shipped system needs none of its expressions (eplab.system.Family), and
importing sympy would cost it 0.3 s; so eplab.system and eplab.codegen reach sympy through
`sp`, which imports it when one of its names is first read.
"""

import importlib


class _Sympy:
    def __getattr__(self, name: str):
        return getattr(importlib.import_module("sympy"), name)


sp = _Sympy()
