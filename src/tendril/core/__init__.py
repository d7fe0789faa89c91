"""The paper's method as a pure library: no I/O, no clocks, no sockets.

lattice (Sec. II.A), rewards (Eq. 1), features (Eq. 7, 8), policy (Eq. 4-6, 9),
qac (Algorithm 1, one execution), vectorized (Algorithm 1, N executions).
"""
