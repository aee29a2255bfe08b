"""How closely a value recorded on one machine must be reproduced on another.

Bit-identity holds only within one machine and one set of versions, and the tests that need it
compute both sides themselves. A value recorded once (a reference output pasted into a test, a
best known or a result committed under results/) was computed by another CPU, whose BLAS/LAPACK
kernels, numpy SIMD transcendentals and numba host-CPU code (FMA or not) round differently: a few
ulp per operation, ~1e-15 relative. The model is a small linear solve and eigenproblem per
harmonic; perturbing a design by 1e-14 relative moves its value by at most ~1e-12 relative (an
amplification below 100, measured at the reference designs of tests/test_model_reference.py and
at every committed best known), so round-off from another machine stays near 1e-13.
``RECORDED_RTOL`` leaves four orders of magnitude above that and still catches any change to
the model that moves a value by more than one part in 1e9.
"""

RECORDED_RTOL = 1e-9
"""Relative tolerance for a model value recorded on another machine (see the module docstring)."""
