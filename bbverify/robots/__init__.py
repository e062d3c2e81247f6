"""Case study 1: multi-robot coordination with MPC controllers under Black-Box Simplex.

Nothing in the trusted core (decision module, kernel, certificates, reach) imports
this package.
"""
