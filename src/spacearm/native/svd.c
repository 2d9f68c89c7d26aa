/* Small SVD kernels: written by the inverse module work.
 *
 * Thin SVD of small wide matrices by one-sided (Hestenes) Jacobi, and the singular-value
 * based robust inverses of spacearm.maths.inverse (paper eqs. 31-34, notes E13): plain truncated
 * pseudoinverse, singular value filtering (SVF), fixed and variable damped least squares.
 *
 * Plain C99: no Python API, no numpy headers, no malloc. All arrays are row-major doubles in
 * caller-provided buffers; inputs and outputs must not alias. Compiled into spacearm.native._kernels
 * together with kernels.c into spacearm.native._kernels and loaded with ctypes by native/svd.py.
 *
 * Sizes: 1 <= m <= SA_MAX_M, m <= n <= SA_MAX_N (wide matrices; transpose tall ones first).
 * Entries must be finite; any magnitude works (exact power-of-two scaling), except that the
 * singular values themselves must be representable (max |a| * sqrt(m n) <= DBL_MAX).
 */
#include <float.h>
#include <math.h>
#include <string.h>

#include "svf.h"

#ifndef SA_EXPORT /* build_pinfast.py defines it empty: hidden inside the C++ extension */
#if defined(__GNUC__) || defined(__clang__)
#define SA_EXPORT __attribute__((visibility("default")))
#else
#define SA_EXPORT
#endif
#endif

#define SA_MAX_M 8
#define SA_MAX_N 32
#define SA_MAX_SWEEPS 60
/* Rotation threshold: rows p, q count as orthogonal when |w_p.w_q| <= tol ||w_p|| ||w_q||. */
#define SA_ORTH_TOL (2.0 * DBL_EPSILON)

enum { SA_PINV = 0, SA_SVF = 1, SA_DLS = 2, SA_DLS_VARIABLE = 3 };

/* One call of sa_robust_inverse. Layout mirrored by spacearm.native.svd._Job (ctypes). */
typedef struct sa_job {
    int m, n;          /* A is m x n, 1 <= m <= 8, m <= n <= 32 */
    int method;        /* SA_PINV, SA_SVF, SA_DLS, SA_DLS_VARIABLE */
    int flags;         /* reserved, 0 */
    double params[4];  /* pinv: rcond | svf: sigma0, nu | dls: lambda | dls_var: lambda_max, eps */
    const double *A;   /* in: m x n */
    double *X;         /* out: n x m robust inverse */
    double *S;         /* out: m singular values, descending (may be NULL) */
    double *U;         /* out: m x m (may be NULL) */
    double *Vt;        /* out: m x n (may be NULL) */
    double *Ahat;      /* out: m x n filtered matrix U diag(f(s)) Vt, SVF only (may be NULL) */
    double *diag;      /* out: [cond, damping, engaged (0/1), sweeps] (may be NULL) */
} sa_job;

SA_EXPORT int sa_max_m(void) { return SA_MAX_M; }
SA_EXPORT int sa_max_n(void) { return SA_MAX_N; }

static void fill(double *x, int len, double value)
{
    for (int i = 0; i < len; ++i) x[i] = value;
}

/* Replace zero row i of Vt (m x n) by a unit vector orthogonal to rows 0..i-1 (orthonormal).
 * Starts from the coordinate vector with the largest residual (>= 1/n) and applies
 * Gram-Schmidt twice. */
static void complete_row(int i, int n, double *Vt)
{
    double *v = Vt + i * n;
    int best = 0;
    double best_res = -1.0;
    for (int k = 0; k < n; ++k) {
        double res = 1.0;
        for (int j = 0; j < i; ++j) res -= Vt[j * n + k] * Vt[j * n + k];
        if (res > best_res) {
            best_res = res;
            best = k;
        }
    }
    fill(v, n, 0.0);
    v[best] = 1.0;
    for (int pass = 0; pass < 2; ++pass) {
        for (int j = 0; j < i; ++j) {
            const double *w = Vt + j * n;
            double d = 0.0;
            for (int k = 0; k < n; ++k) d += v[k] * w[k];
            for (int k = 0; k < n; ++k) v[k] -= d * w[k];
        }
    }
    double nrm = 0.0;
    for (int k = 0; k < n; ++k) nrm += v[k] * v[k];
    nrm = sqrt(nrm);
    for (int k = 0; k < n; ++k) v[k] /= nrm;
}

/* Thin SVD A = U diag(S) Vt of a wide matrix (m <= n) by one-sided Jacobi on the rows of A
 * (Hestenes' method applied to A^T): plane rotations from the left orthogonalise the rows,
 * W = U^T A, then S_i = ||w_i|| and Vt_i = w_i / S_i. Small singular values are computed to
 * high relative accuracy (no A A^T is formed).
 *
 * Outputs: U (m x m, orthogonal: a product of rotations, so columns belonging to zero singular
 * values are automatically an orthonormal completion), S (m, descending, >= 0), Vt (m x n,
 * orthonormal rows). A row of Vt whose singular value is exactly zero (or below
 * DBL_MIN * max |a|) gets S_i = 0 and is replaced by a unit vector orthogonal to the preceding
 * rows, so Vt always has orthonormal rows; that row is then an arbitrary null-space direction.
 *
 * Returns the number of sweeps (>= 1; the last one performs no rotation), -1 if the input is
 * not finite (outputs NaN) or the iteration did not converge in SA_MAX_SWEEPS sweeps (outputs
 * hold the last iterate), -2 for unsupported sizes. */
/* The state of one sa_svd between its phases (prepare, sweeps, finish): sa_svd runs them in
 * turn; sa_svd2 runs two of them with the sweeps of both interleaved pair by pair, each
 * matrix's operations exactly those of its own sa_svd (so the same bits), the two dependency
 * chains overlapping in the CPU. */
typedef struct sa_svd_state {
    int m, n, ex, sweeps, converged;
    double zero2;
    double *U, *S, *W;
} sa_svd_state;

/* Scaling, U = I, the zero threshold. Returns 0, -1 for non-finite input (outputs NaN), -2
 * for unsupported sizes. */
static int svd_prepare(sa_svd_state *st, int m, int n, const double *A, double *U, double *S,
                       double *Vt)
{
    if (m < 1 || n < m || m > SA_MAX_M || n > SA_MAX_N) return -2;
    const int mn = m * n;
    double amax = 0.0;
    for (int k = 0; k < mn; ++k) {
        const double a = fabs(A[k]);
        if (!(a <= DBL_MAX)) { /* inf or NaN */
            fill(U, m * m, NAN);
            fill(S, m, NAN);
            fill(Vt, mn, NAN);
            return -1;
        }
        if (a > amax) amax = a;
    }
    /* Exact power-of-two scaling to max |a| in [0.5, 1): squared norms neither overflow nor
     * underflow whatever the magnitude of A. */
    int ex = 0;
    if (amax > 0.0) frexp(amax, &ex);
    double *W = Vt; /* rows are rotated in place */
    if (ex > -1000) {
        const double scale = ldexp(1.0, -ex);
        for (int k = 0; k < mn; ++k) W[k] = A[k] * scale;
    } else { /* subnormal max |a|: 2^-ex itself would overflow */
        for (int k = 0; k < mn; ++k) W[k] = ldexp(A[k], -ex);
    }
    fill(U, m * m, 0.0);
    for (int i = 0; i < m; ++i) U[i * m + i] = 1.0;

    /* Rows below eps * ||A||_F are numerically zero: rotating them against the others only
     * stirs rounding noise and would never meet the orthogonality test (LAPACK's dgesvj skips
     * them the same way). */
    double fro2 = 0.0;
    for (int k = 0; k < mn; ++k) fro2 += W[k] * W[k];
    st->m = m;
    st->n = n;
    st->ex = ex;
    st->zero2 = (double)n * DBL_EPSILON * DBL_EPSILON * fro2;
    st->sweeps = 0;
    st->converged = (m == 1);
    st->U = U;
    st->S = S;
    st->W = W;
    return 0;
}

/* The plane rotation of rows p, q of one sweep; returns whether it rotated. */
static inline int svd_pair(sa_svd_state *st, int p, int q)
{
    const int m = st->m, n = st->n;
    double *W = st->W, *U = st->U;
    double *wp = W + p * n, *wq = W + q * n;
    double alpha = 0.0, beta = 0.0, gamma = 0.0;
    for (int k = 0; k < n; ++k) {
        alpha += wp[k] * wp[k];
        beta += wq[k] * wq[k];
        gamma += wp[k] * wq[k];
    }
    if (alpha <= st->zero2 || beta <= st->zero2) return 0;
    if (fabs(gamma) <= SA_ORTH_TOL * sqrt(alpha) * sqrt(beta)) return 0;
    /* Rotation annihilating w_p.w_q; the smaller of the two angles. */
    const double zeta = (beta - alpha) / (2.0 * gamma);
    double t;
    if (fabs(zeta) > 1e150)
        t = 0.5 / zeta;
    else
        t = (zeta >= 0.0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
    const double c = 1.0 / sqrt(1.0 + t * t), s = c * t;
    for (int k = 0; k < n; ++k) {
        const double x = wp[k], y = wq[k];
        wp[k] = c * x - s * y;
        wq[k] = s * x + c * y;
    }
    /* A = U W = (U R^T)(R W): columns p, q of U get the same rotation. */
    for (int i = 0; i < m; ++i) {
        const double x = U[i * m + p], y = U[i * m + q];
        U[i * m + p] = c * x - s * y;
        U[i * m + q] = s * x + c * y;
    }
    return 1;
}

/* Singular values from the row norms, sorted, Vt rows normalised (or completed). Returns the
 * sweep count, or -1 when the iteration did not converge. */
static int svd_finish(sa_svd_state *st)
{
    const int m = st->m, n = st->n, ex = st->ex;
    double *W = st->W, *U = st->U, *S = st->S;
    if (m == 1) st->sweeps = 1;

    for (int i = 0; i < m; ++i) {
        double nrm = 0.0;
        for (int k = 0; k < n; ++k) nrm += W[i * n + k] * W[i * n + k];
        S[i] = sqrt(nrm);
    }
    /* Selection sort, descending; permute rows of W and columns of U alongside. */
    for (int i = 0; i < m - 1; ++i) {
        int jmax = i;
        for (int j = i + 1; j < m; ++j)
            if (S[j] > S[jmax]) jmax = j;
        if (jmax == i) continue;
        double tmp = S[i];
        S[i] = S[jmax];
        S[jmax] = tmp;
        for (int k = 0; k < n; ++k) {
            tmp = W[i * n + k];
            W[i * n + k] = W[jmax * n + k];
            W[jmax * n + k] = tmp;
        }
        for (int r = 0; r < m; ++r) {
            tmp = U[r * m + i];
            U[r * m + i] = U[r * m + jmax];
            U[r * m + jmax] = tmp;
        }
    }
    for (int i = 0; i < m; ++i) {
        /* numerically zero rows (see zero2) are exact zeros with a completed Vt row */
        if (S[i] >= DBL_MIN && S[i] * S[i] > st->zero2) { /* relative to max |a| after scaling */
            const double si = S[i];
            for (int k = 0; k < n; ++k) W[i * n + k] /= si;
            S[i] = ldexp(si, ex);
        } else {
            S[i] = 0.0;
            complete_row(i, n, W);
        }
    }
    return st->converged ? st->sweeps : -1;
}

/* Thin SVD A = U diag(S) Vt of a wide matrix (m <= n) by one-sided Jacobi on the rows of A
 * (Hestenes' method applied to A^T): plane rotations from the left orthogonalise the rows,
 * W = U^T A, then S_i = ||w_i|| and Vt_i = w_i / S_i. Small singular values are computed to
 * high relative accuracy (no A A^T is formed).
 *
 * Outputs: U (m x m, orthogonal: a product of rotations, so columns belonging to zero singular
 * values are automatically an orthonormal completion), S (m, descending, >= 0), Vt (m x n,
 * orthonormal rows). A row of Vt whose singular value is exactly zero (or below
 * DBL_MIN * max |a|) gets S_i = 0 and is replaced by a unit vector orthogonal to the preceding
 * rows, so Vt always has orthonormal rows; that row is then an arbitrary null-space direction.
 *
 * Returns the number of sweeps (>= 1; the last one performs no rotation), -1 if the input is
 * not finite (outputs NaN) or the iteration did not converge in SA_MAX_SWEEPS sweeps (outputs
 * hold the last iterate), -2 for unsupported sizes. */
SA_EXPORT int sa_svd(int m, int n, const double *A, double *U, double *S, double *Vt)
{
    sa_svd_state st;
    const int rc = svd_prepare(&st, m, n, A, U, S, Vt);
    if (rc) return rc;
    while (!st.converged && st.sweeps < SA_MAX_SWEEPS) {
        ++st.sweeps;
        int rotated = 0;
        for (int p = 0; p < m - 1; ++p)
            for (int q = p + 1; q < m; ++q) rotated |= svd_pair(&st, p, q);
        if (!rotated) st.converged = 1;
    }
    return svd_finish(&st);
}

/* Two independent sa_svd of one size (A1 -> U1, S1, Vt1 and A2 -> U2, S2, Vt2), their sweeps
 * interleaved pair by pair: each matrix's results are bit for bit those of its own sa_svd
 * (the same operations in the same order), in about the time of one and a half (two
 * dependency chains side by side). Return codes in rc[0], rc[1] (as sa_svd's). */
SA_EXPORT void sa_svd2(int m, int n, const double *A1, double *U1, double *S1, double *Vt1,
                       const double *A2, double *U2, double *S2, double *Vt2, int *rc)
{
    sa_svd_state s1, s2;
    rc[0] = svd_prepare(&s1, m, n, A1, U1, S1, Vt1);
    rc[1] = svd_prepare(&s2, m, n, A2, U2, S2, Vt2);
    int go1 = rc[0] == 0, go2 = rc[1] == 0;
    for (;;) {
        const int a1 = go1 && !s1.converged && s1.sweeps < SA_MAX_SWEEPS;
        const int a2 = go2 && !s2.converged && s2.sweeps < SA_MAX_SWEEPS;
        if (!a1 && !a2) break;
        int r1 = 0, r2 = 0;
        if (a1) ++s1.sweeps;
        if (a2) ++s2.sweeps;
        for (int p = 0; p < m - 1; ++p)
            for (int q = p + 1; q < m; ++q) {
                if (a1) r1 |= svd_pair(&s1, p, q);
                if (a2) r2 |= svd_pair(&s2, p, q);
            }
        if (a1 && !r1) s1.converged = 1;
        if (a2 && !r2) s2.converged = 1;
    }
    if (go1) rc[0] = svd_finish(&s1);
    if (go2) rc[1] = svd_finish(&s2);
}

/* X (n x m) = Vt^T diag(gain) U^T = sum_k gain_k v_k u_k^T  (m <= SA_MAX_M; S is unused). */
SA_EXPORT void sa_filtered_pinv(int m, int n, const double *U, const double *S, const double *Vt,
                                const double *gain, double *X)
{
    (void)S;
    double gu[SA_MAX_M * SA_MAX_M]; /* gu[k][i] = gain_k U[i][k] */
    double *pgu = gu;
    if (m < 1 || m > SA_MAX_M) return;
    for (int k = 0; k < m; ++k)
        for (int i = 0; i < m; ++i) pgu[k * m + i] = gain[k] * U[i * m + k];
    for (int j = 0; j < n; ++j) {
        double *x = X + j * m;
        for (int i = 0; i < m; ++i) x[i] = 0.0;
        for (int k = 0; k < m; ++k) {
            const double v = Vt[k * n + j];
            const double *g = pgu + k * m;
            for (int i = 0; i < m; ++i) x[i] += v * g[i];
        }
    }
}

/* SVF filter of notes E13 (eq. 33): f(s) = s + 2 s0 / (s^2 + nu s + 2). */
static double svf_f(double s, double sigma0, double nu)
{
    return s + 2.0 * sigma0 / (s * s + nu * s + 2.0);
}

/* SVD + gain selection + X = V diag(gain) U^T in one call (see sa_job). Returns the sweep
 * count of sa_svd, -1 on non-finite input / non-convergence (X and diag are NaN), -2 for bad
 * sizes, -3 for an unknown method. */
SA_EXPORT int sa_robust_inverse(sa_job *job)
{
    const int m = job->m, n = job->n;
    if (m < 1 || n < m || m > SA_MAX_M || n > SA_MAX_N) return -2;
    if (job->method < SA_PINV || job->method > SA_DLS_VARIABLE) return -3;
    double Ub[SA_MAX_M * SA_MAX_M], Sb[SA_MAX_M], Vb[SA_MAX_M * SA_MAX_N], g[SA_MAX_M];
    double *U = job->U ? job->U : Ub;
    double *S = job->S ? job->S : Sb;
    double *Vt = job->Vt ? job->Vt : Vb;
    const int rc = sa_svd(m, n, job->A, U, S, Vt);
    if (rc < 0) {
        fill(job->X, m * n, NAN);
        if (job->Ahat) fill(job->Ahat, m * n, NAN);
        if (job->diag) {
            fill(job->diag, 3, NAN);
            job->diag[3] = (double)rc;
        }
        return rc;
    }
    const double smax = S[0], smin = S[m - 1];
    const double *p = job->params;
    double lambda = 0.0;
    int engaged = 0;
    switch (job->method) {
    case SA_PINV: { /* eq. 31, truncated below rcond * s_max (numpy's convention) */
        const double cutoff = p[0] * smax;
        for (int k = 0; k < m; ++k) {
            if (S[k] > cutoff) {
                g[k] = 1.0 / S[k];
            } else {
                g[k] = 0.0;
                engaged = 1;
            }
        }
        break;
    }
    case SA_SVF: { /* eqs. 33-34, notes E13: gain 1/f(s_i), f(0) = s0 */
        if (sa_svf_gains(m, S, p[0], p[1], g)) engaged = 1;
        break;
    }
    case SA_DLS: /* gain s / (s^2 + l^2) */
    case SA_DLS_VARIABLE: {
        double l2;
        if (job->method == SA_DLS) {
            l2 = p[0] * p[0];
        } else { /* Nakamura / Maciejewski-Klein variable damping */
            const double eps = p[1];
            if (smin >= eps) {
                l2 = 0.0;
            } else {
                const double r = smin / eps;
                l2 = (1.0 - r * r) * p[0] * p[0];
            }
            engaged = l2 > 0.0;
        }
        lambda = sqrt(l2);
        for (int k = 0; k < m; ++k) {
            const double s = S[k], d = s * s + l2;
            g[k] = d > 0.0 ? s / d : 0.0;
            if (job->method == SA_DLS && l2 > SA_ENGAGE_TOL * s * s) engaged = 1;
        }
        break;
    }
    }
    sa_filtered_pinv(m, n, U, S, Vt, g, job->X);
    if (job->Ahat) {
        if (job->method == SA_SVF) {
            for (int k = 0; k < m; ++k) g[k] = svf_f(S[k], p[0], p[1]);
            for (int i = 0; i < m; ++i) {
                double *a = job->Ahat + i * n;
                for (int j = 0; j < n; ++j) a[j] = 0.0;
                for (int k = 0; k < m; ++k) {
                    const double c = U[i * m + k] * g[k];
                    const double *v = Vt + k * n;
                    for (int j = 0; j < n; ++j) a[j] += c * v[j];
                }
            }
        } else {
            fill(job->Ahat, m * n, NAN);
        }
    }
    if (job->diag) {
        job->diag[0] = smin > 0.0 ? smax / smin : INFINITY;
        job->diag[1] = lambda;
        job->diag[2] = engaged ? 1.0 : 0.0;
        job->diag[3] = (double)rc;
    }
    return rc;
}

/* Convenience: SVF inverse (eq. 34) X (n x m) of A (m x n) and its singular values S_out
 * (length m, may be NULL). Returns as sa_robust_inverse. */
SA_EXPORT int sa_pinv_svf(int m, int n, const double *A, double sigma0, double nu, double *X,
                          double *S_out)
{
    sa_job job;
    memset(&job, 0, sizeof job);
    job.m = m;
    job.n = n;
    job.method = SA_SVF;
    job.params[0] = sigma0;
    job.params[1] = nu;
    job.A = A;
    job.X = X;
    job.S = S_out;
    return sa_robust_inverse(&job);
}
