"""Analysis of a design point: how conservative its certificate is.

monodromy.py decides periodic sampling exactly, falsify.py searches aperiodic
transmission sequences against a direct certificate, conservatism.py measures the
certified boxes against both (with its figure), paper.py compares the design with the
numbers printed in the paper. Imports the certificates and the plant, nothing above.
"""
