"""The design tool's version: ``host_design.__version__``, written into design.json.

A module of its own at the bottom of the layers, so that host_design.outputs.output
can name the version without importing the package's public API (host_design).
"""

__version__ = "0.1.0"
