"""Case study 2: groups of F-16 aircraft with ACAS Xu under Black-Box Simplex.

Nothing in the trusted core (decision module, kernel, certificates, reach) imports
this package.
"""
