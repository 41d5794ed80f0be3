"""eplab: a numerical laboratory for the elastic pendulum at higher-order resonance."""

__version__ = "0.1.0"
