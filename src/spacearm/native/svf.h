/* The singular value filter of eqs. 33-34 (notes E13), shared by svd.c (sa_robust_inverse)
 * and kernels.c (sa_tprns_svf): the one C definition of the SVF gain and of "engaged".
 * Its reference is spacearm.maths.inverse (svf_filter, _np_gains, ENGAGE_TOL); the value of
 * SA_ENGAGE_TOL is checked against ENGAGE_TOL through sa_engage_tol() by the parity tests. */
#ifndef SPACEARM_SVF_H
#define SPACEARM_SVF_H

/* "Engaged": the modified gain differs from 1/s by more than this relative amount. */
#define SA_ENGAGE_TOL 1e-3

/* Gains 1/f(s_k), f(s) = s + 2 s0 / (s^2 + nu s + 2), of m singular values S into g; returns
 * 1 when the filter engaged on one of them (f(s)/s - 1 > SA_ENGAGE_TOL). */
static inline int sa_svf_gains(int m, const double *S, double s0, double nu, double *g) {
    int engaged = 0;
    for (int k = 0; k < m; ++k) {
        const double s = S[k], q = s * s + nu * s + 2.0;
        g[k] = 1.0 / (s + 2.0 * s0 / q);
        if (2.0 * s0 > SA_ENGAGE_TOL * s * q) engaged = 1; /* f(s)/s - 1 > tol */
    }
    return engaged;
}

#endif
