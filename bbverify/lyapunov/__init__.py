"""Classical Simplex's Lyapunov machinery: invariant ellipsoids synthesised by SDP.
"""
