"""The certificates of a plant and the search for them (docs/theory.md).

protocol.py (constants of the UGES protocols), matrices.py (error-coordinate matrices
for given gains), lmi.py (Conditions 1 and 2 as SDPs), timing.py (the MATI functions),
plain.py (the error system in plain coordinates), direct.py (the direct certificate),
appendix.py (the paper's appendix constants), chain.py (the repaired
singular-perturbation chain); design.py is the search over gains and grid points
(:class:`~host_design.certificates.design.Designer`) and certify.py picks the issued
certificate of its winning point. Imports only host_design.plant below it.
"""
