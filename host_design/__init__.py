"""spo design tool: certified observer gains, MATI bounds and firmware configuration.

Implements the design procedure of the paper
(`/work/shared/paper/observer-spncs-measurement-noise.tex`); see docs/design.md.
"""

__version__ = "0.1.0"
