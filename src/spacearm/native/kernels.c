/* Small dense kernels for spacearm's hot paths, loaded with ctypes (see native/loader.py, native/kernels.py).
 *
 * The Python extension init below exists only so that setuptools builds this file into the
 * package; the functions are called through ctypes on preallocated numpy buffers.
 * Conventions: Pinocchio/Eigen matrices arrive column-major ("F"); spacearm's own outputs are
 * row-major ("C"). All quantities are SI, world (inertial) axes, about the system CoM.
 */
#ifndef SA_NO_PYTHON /* compiled into spacearm.native._pinfast too (build_pinfast.py) */
#include <Python.h>

static struct PyModuleDef kernels_module = {PyModuleDef_HEAD_INIT, "_kernels", NULL, -1, NULL};
PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&kernels_module); }
#endif
#include <math.h>

#include "kernels.h"

/* State x = [p_b(3), q_b wxyz(4), q(n), ...] -> Pinocchio q = [p_b, qx qy qz qw, q]. */
void sa_fill_qpin(int n, const double *x, double *qpin) {
    qpin[0] = x[0]; qpin[1] = x[1]; qpin[2] = x[2];
    qpin[3] = x[4]; qpin[4] = x[5]; qpin[5] = x[6]; qpin[6] = x[3];
    for (int k = 0; k < n; ++k) qpin[7 + k] = x[7 + k];
}

/* Inverse of a 3x3 row-major matrix by cofactors; returns the determinant. */
double sa_inv3(const double *A, double *X) {
    double c00 = A[4] * A[8] - A[5] * A[7];
    double c01 = A[5] * A[6] - A[3] * A[8];
    double c02 = A[3] * A[7] - A[4] * A[6];
    double det = A[0] * c00 + A[1] * c01 + A[2] * c02;
    double id = 1.0 / det;
    X[0] = c00 * id;
    X[1] = (A[2] * A[7] - A[1] * A[8]) * id;
    X[2] = (A[1] * A[5] - A[2] * A[4]) * id;
    X[3] = c01 * id;
    X[4] = (A[0] * A[8] - A[2] * A[6]) * id;
    X[5] = (A[2] * A[3] - A[0] * A[5]) * id;
    X[6] = c02 * id;
    X[7] = (A[1] * A[6] - A[0] * A[7]) * id;
    X[8] = (A[0] * A[4] - A[1] * A[3]) * id;
    return det;
}

/* Momentum quantities of the free-floating robot (paper eqs. 4-7, notes E1-E4).
 * Inputs: Ag (6 x nv, F) centroidal momentum map, rows (linear; angular about the CoM),
 *         world axes, columns for Pinocchio's v = (v_b_local, w_b_local, dq);
 *         J (6 x nv, F) Pinocchio's world joint Jacobian of the end-effector's parent joint
 *         (spatial velocity at the world origin, rows linear; angular);
 *         Rb (3x3, F) base rotation; Rf, tf (3x3 F, 3) placement of the end-effector's parent
 *         joint; off (3) end-effector point in that joint's frame; com (3) system CoM;
 *         mask (n) 1 where joint k moves the end-effector; M total mass.
 * Outputs (row-major): IS, ISinv (3x3), IM (3xn), JS (3x3), JM, JG (3xn), pe, rg (3),
 *         JTw (3xn) = sum m_i J_Ti, Avw (3x3) linear momentum per unit base angular velocity.
 */
void sa_momentum(int n, const double *Ag, const double *J, const double *Rb, const double *Rf,
                 const double *tf, const double *off, const double *com, const double *mask,
                 double M, double *IS, double *ISinv, double *IM, double *JS, double *JM,
                 double *JG, double *pe, double *rg, double *JTw, double *Avw) {
    const int ld = 6; /* leading dimension of Ag and J */
    /* I_S = Ag[3:6, 3:6] Rb^T,  Avw = Ag[0:3, 3:6] Rb^T (Rb^T[k][j] = Rb[j][k] = Rb[j + 3k]) */
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
            double s = 0.0, t = 0.0;
            for (int k = 0; k < 3; ++k) {
                double rjk = Rb[j + 3 * k];
                s += Ag[(3 + i) + ld * (3 + k)] * rjk;
                t += Ag[i + ld * (3 + k)] * rjk;
            }
            IS[3 * i + j] = s;
            Avw[3 * i + j] = t;
        }
    }
    /* symmetrise I_S (it is symmetric in exact arithmetic) */
    for (int i = 0; i < 3; ++i)
        for (int j = i + 1; j < 3; ++j) {
            double a = 0.5 * (IS[3 * i + j] + IS[3 * j + i]);
            IS[3 * i + j] = a;
            IS[3 * j + i] = a;
        }
    sa_inv3(IS, ISinv);
    for (int i = 0; i < 3; ++i) {
        rg[i] = com[i];
        pe[i] = tf[i] + Rf[i] * off[0] + Rf[i + 3] * off[1] + Rf[i + 6] * off[2];
    }
    double d0 = pe[0] - rg[0], d1 = pe[1] - rg[1], d2 = pe[2] - rg[2];
    /* J_S = -[d x] */
    JS[0] = 0.0; JS[1] = d2;  JS[2] = -d1;
    JS[3] = -d2; JS[4] = 0.0; JS[5] = d0;
    JS[6] = d1;  JS[7] = -d0; JS[8] = 0.0;
    double invM = 1.0 / M;
    for (int k = 0; k < n; ++k) {
        const double *Ac = Ag + ld * (6 + k);
        const double *Jc = J + ld * (6 + k);
        double mk = mask[k];
        /* J_Te column = J_lin + J_ang x p_e */
        double wx = Jc[3] * mk, wy = Jc[4] * mk, wz = Jc[5] * mk;
        double te0 = Jc[0] * mk + (wy * pe[2] - wz * pe[1]);
        double te1 = Jc[1] * mk + (wz * pe[0] - wx * pe[2]);
        double te2 = Jc[2] * mk + (wx * pe[1] - wy * pe[0]);
        for (int i = 0; i < 3; ++i) {
            IM[n * i + k] = Ac[3 + i];
            JTw[n * i + k] = Ac[i];
        }
        JM[k] = te0 - Ac[0] * invM;
        JM[n + k] = te1 - Ac[1] * invM;
        JM[2 * n + k] = te2 - Ac[2] * invM;
    }
    /* J_G = J_M - J_S (I_S^-1 I_M) */
    double S[9];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            S[3 * i + j] = JS[3 * i] * ISinv[j] + JS[3 * i + 1] * ISinv[3 + j] +
                           JS[3 * i + 2] * ISinv[6 + j];
    for (int k = 0; k < n; ++k) {
        double m0 = IM[k], m1 = IM[n + k], m2 = IM[2 * n + k];
        for (int i = 0; i < 3; ++i)
            JG[n * i + k] = JM[n * i + k] - (S[3 * i] * m0 + S[3 * i + 1] * m1 + S[3 * i + 2] * m2);
    }
}

/* Base twist implied by momentum (P_world, L about the CoM, world) and joint rates dq:
 * w_b = I_S^-1 (L - I_M dq);  v_b = (P - Avw w_b - JTw dq) / M  (base-origin velocity, world). */
void sa_base_velocity(int n, const double *ISinv, const double *IM, const double *JTw,
                      const double *Avw, double M, const double *P, const double *L,
                      const double *dq, double *v, double *w) {
    double b[3], lin[3];
    for (int i = 0; i < 3; ++i) {
        double s = 0.0, t = 0.0;
        for (int k = 0; k < n; ++k) {
            s += IM[n * i + k] * dq[k];
            t += JTw[n * i + k] * dq[k];
        }
        b[i] = L[i] - s;
        lin[i] = t;
    }
    for (int i = 0; i < 3; ++i) w[i] = ISinv[3 * i] * b[0] + ISinv[3 * i + 1] * b[1] + ISinv[3 * i + 2] * b[2];
    for (int i = 0; i < 3; ++i)
        v[i] = (P[i] - (Avw[3 * i] * w[0] + Avw[3 * i + 1] * w[1] + Avw[3 * i + 2] * w[2]) - lin[i]) / M;
}

/* Total momentum at a state (Workspace.momentum, the log rows' mom_P / mom_L columns):
 *   P = M v_b + A_vw w_b + J_Tw dq,   L = I_S w_b + I_M dq   (row-major 3x3 and 3xn). */
void sa_momentum_PL(int n, double M, const double *Avw, const double *JTw, const double *IS,
                    const double *IM, const double *v, const double *w, const double *dq,
                    double *P, double *L) {
    for (int i = 0; i < 3; ++i) {
        double a = Avw[3 * i] * w[0] + Avw[3 * i + 1] * w[1] + Avw[3 * i + 2] * w[2];
        double b = IS[3 * i] * w[0] + IS[3 * i + 1] * w[1] + IS[3 * i + 2] * w[2];
        double s = 0.0, t = 0.0;
        for (int k = 0; k < n; ++k) {
            s += JTw[n * i + k] * dq[k];
            t += IM[n * i + k] * dq[k];
        }
        P[i] = M * v[i] + a + s;
        L[i] = b + t;
    }
}

/* ---------------------------------------------------------------------------------------------
 * The central controller's cycle around the planner (control/central.py, CentralController.step):
 * the Python-float arithmetic of its fast path, operation for operation (no FMA: ISO C mode).
 *
 * sa_central_refs: steps 1-2 at time t. par = [T, ramp, peak_rate, accel, k_ee, k_att,
 * reactionless, hold] (Trapezoid; gains; 1.0 = true). The end-effector line p0 + s d
 * (velocity sdot d), the base attitude quat_exp(s rotvec) (x) q0 (omega sdot rotvec) or, with
 * hold, q0 (omega 0); e_pos = p_ref - p_ee, e_att = quat_log(q_ref (x) conj(q)); the feedback
 * x_dot = v_ref + k_ee e_pos (if k_ee != 0), w_b = w_ref + k_att e_att (if k_att != 0 and
 * not reactionless). Writes head = [x_dot (3), w_b (3), (rate_scale: untouched), p_ref (3),
 * q_ref (4)] and err = [|e_pos|, |e_att|]. Returns -1 (nothing written) when the attitude
 * error quaternion is zero (quat_log raises there), else 0. */
static double sa_small = 1e-4; /* attitude._SMALL */

int sa_central_refs(double t, const double *par, const double *p0, const double *d,
                    const double *rotvec, const double *q0, const double *p_ee,
                    const double *q, double *head, double *err) {
    const double T = par[0], ta = par[1], peak = par[2], accel = par[3];
    double s, sd;
    if (t <= 0.0) {
        s = 0.0; sd = 0.0;
    } else if (t >= T) {
        s = 1.0; sd = 0.0;
    } else if (t < ta) {
        s = 0.5 * accel * t * t; sd = accel * t;
    } else if (t <= T - ta) {
        s = peak * (t - 0.5 * ta); sd = peak;
    } else {
        double r = T - t;
        s = 1.0 - 0.5 * accel * r * r; sd = accel * (T - t);
    }
    double pr[3], v[3], w[3], qr[4];
    for (int i = 0; i < 3; ++i) {
        pr[i] = p0[i] + s * d[i];
        v[i] = sd * d[i];
    }
    if (par[7] != 0.0) {
        for (int i = 0; i < 4; ++i) qr[i] = q0[i];
        w[0] = w[1] = w[2] = 0.0;
    } else {
        /* quat_exp(s rotvec) */
        double vx = s * rotvec[0], vy = s * rotvec[1], vz = s * rotvec[2];
        double angle = sqrt(vx * vx + vy * vy + vz * vz);
        double half = 0.5 * angle, k;
        if (angle < sa_small) {
            double a2 = angle * angle;
            k = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0;
        } else {
            k = sin(half) / angle;
        }
        double aw = cos(half), ax = k * vx, ay = k * vy, az = k * vz;
        double bw = q0[0], bx = q0[1], by = q0[2], bz = q0[3];
        qr[0] = aw * bw - ax * bx - ay * by - az * bz;
        qr[1] = aw * bx + ax * bw + ay * bz - az * by;
        qr[2] = aw * by - ax * bz + ay * bw + az * bx;
        qr[3] = aw * bz + ax * by - ay * bx + az * bw;
        for (int i = 0; i < 3; ++i) w[i] = sd * rotvec[i];
    }
    double ex = pr[0] - p_ee[0], ey = pr[1] - p_ee[1], ez = pr[2] - p_ee[2];
    /* q_err = q_ref (x) conj(q), then quat_log */
    {
        double aw = qr[0], ax = qr[1], ay = qr[2], az = qr[3];
        double bw = q[0], bx = -q[1], by = -q[2], bz = -q[3];
        double qw = aw * bw - ax * bx - ay * by - az * bz;
        double qx = aw * bx + ax * bw + ay * bz - az * by;
        double qy = aw * by - ax * bz + ay * bw + az * bx;
        double qz = aw * bz + ax * by - ay * bx + az * bw;
        if (qw < 0.0) {
            qw = -qw; qx = -qx; qy = -qy; qz = -qz;
        }
        double sn = sqrt(qx * qx + qy * qy + qz * qz), k;
        if (sn == 0.0 && qw == 0.0) return -1;
        if (sn < sa_small * qw) {
            double rr = sn / qw;
            double r2 = rr * rr;
            k = (2.0 / qw) * (1.0 - r2 / 3.0 + r2 * r2 / 5.0);
        } else {
            k = 2.0 * atan2(sn, qw) / sn;
        }
        double rx = k * qx, ry = k * qy, rz = k * qz;
        err[0] = sqrt(ex * ex + ey * ey + ez * ez);
        err[1] = sqrt(rx * rx + ry * ry + rz * rz);
        const double k_ee = par[4], k_att = par[5];
        if (k_ee != 0.0) {
            v[0] = v[0] + k_ee * ex; v[1] = v[1] + k_ee * ey; v[2] = v[2] + k_ee * ez;
        }
        if (k_att != 0.0 && par[6] == 0.0) {
            w[0] = w[0] + k_att * rx; w[1] = w[1] + k_att * ry; w[2] = w[2] + k_att * rz;
        }
    }
    for (int i = 0; i < 3; ++i) {
        head[i] = v[i];
        head[3 + i] = w[i];
        head[7 + i] = pr[i];
    }
    for (int i = 0; i < 4; ++i) head[10 + i] = qr[i];
    return 0;
}

/* sa_central_post: steps 3-4. dq = dq_plan; with a rate limit (lim != NULL) the factor
 * scale = 1 / max_i(|dq_i| / lim_i) when that maximum exceeds 1 (a NaN wins, as np.max) and
 * dq_i *= scale; then the base twist for the momentum (P, L: world; zero for a run that
 * starts at rest) (sa_base_velocity) into v, w. Writes head[6] = scale and returns it. */
double sa_central_post(int n, const double *dq_plan, const double *lim, double *dq,
                       const double *ISinv, const double *IM, const double *JTw,
                       const double *Avw, double M, const double *P, const double *L,
                       double *v, double *w, double *head) {
    double scale = 1.0;
    for (int i = 0; i < n; ++i) dq[i] = dq_plan[i];
    if (lim) {
        double worst = -INFINITY;
        for (int i = 0; i < n; ++i) {
            double x = fabs(dq[i]) / lim[i];
            if (x > worst || x != x) {
                worst = x;
                if (x != x) break;
            }
        }
        if (worst > 1.0) {
            scale = 1.0 / worst;
            for (int i = 0; i < n; ++i) dq[i] = dq[i] * scale;
        }
    }
    head[6] = scale;
    sa_base_velocity(n, ISinv, IM, JTw, Avw, M, P, L, dq, v, w);
    return scale;
}

/* ---------------------------------------------------------------------------------------------
 * TP-RNS with singular value filtering in one call (planners/tprns.py, planners/tprns_native.py).
 *
 * Computes exactly what TPRNS.step does with inverse = "svf" (eq. 41, notes E12, E13, E16, E17):
 *   X_I = I_M^#, X_J = J_M^#  (SVF: gain 1/f(s), f(s) = s + 2 s0 / (s^2 + nu s + 2))
 *   b = L0 - I_S w_b,  x_C = x_dot - x0_dot - J_S w_b
 *   dq = X_I b + X_J x_C - X_I (I_M X_J x_C)
 * and the diagnostics of Planner.diagnose:
 *   R1 = I_S w_b - L0 + I_M dq,  R2 = x_dot - J_S w_b - J_M dq - x0_dot,
 *   singular values of I_M, J_M and J_M P with the exact projector P = I - V_r V_r^T
 *   (r = number of singular values of I_M above 1e-12 s_max), the singularity flag of
 *   planners.base.classify (0 none, 1 dynamic, 2 algorithmic) and "engaged" as in
 *   inverse.InverseInfo (some f(s_i)/s_i - 1 > 1e-3 for either inverse).
 * Inputs row-major: IS, JS (3x3), IM, JM (3xn); vectors of 3. Outputs: dq (n), R1, R2, svI,
 * svJ, svJP (3, descending), flags[2] = {singularity, engaged}. 3 <= n <= 32; no malloc.
 * Returns 0, -1 if an SVD failed (non-finite input: outputs NaN), -2 for a bad n. */
#include "svf.h"

#define SA_TP_MAX_N 32

/* SVF gains 1/f(s_k) of the 3 singular values (as sa_robust_inverse); returns "engaged". */
static int sa_tp_svf_gains(const double *S, double s0, double nu, double *g) {
    return sa_svf_gains(3, S, s0, nu, g);
}

/* The engage tolerance the kernels use (checked against spacearm.maths.inverse.ENGAGE_TOL). */
double sa_engage_tol(void) { return SA_ENGAGE_TOL; }

/* y (3) = A (3 x n) x (n) */
static void sa_tp_mul3n(int n, const double *A, const double *x, double *y) {
    for (int i = 0; i < 3; ++i) {
        double s = 0.0;
        for (int k = 0; k < n; ++k) s += A[n * i + k] * x[k];
        y[i] = s;
    }
}

/* y (n) = X (n x 3) x (3) */
static void sa_tp_muln3(int n, const double *X, const double *x, double *y) {
    for (int j = 0; j < n; ++j) y[j] = X[3 * j] * x[0] + X[3 * j + 1] * x[1] + X[3 * j + 2] * x[2];
}

int sa_tprns_svf(int n, const double *IS, const double *IM, const double *JS, const double *JM,
                 const double *w_b, const double *x_dot, const double *L0, const double *x0_dot,
                 double sigma0_I, double sigma0_J, double nu, double rank_tol, double *dq,
                 double *R1, double *R2, double *svI, double *svJ, double *svJP, int *flags) {
    if (n < 3 || n > SA_TP_MAX_N) return -2;
    double UI[9], VI[3 * SA_TP_MAX_N], UJ[9], VJ[3 * SA_TP_MAX_N], gI[3], gJ[3];
    double XI[3 * SA_TP_MAX_N], XJ[3 * SA_TP_MAX_N], JMP[3 * SA_TP_MAX_N];
    double dqb[SA_TP_MAX_N], dqe[SA_TP_MAX_N], c[SA_TP_MAX_N];
    double ISw[3], JSw[3], b[3], xC[3], t[3], y[3];
    int rc2[2]; /* the SVDs of I_M and J_M side by side: sa_svd's bits, in less time */
    sa_svd2(3, n, IM, UI, svI, VI, JM, UJ, svJ, VJ, rc2);
    if (rc2[0] < 0 || rc2[1] < 0) {
        for (int k = 0; k < n; ++k) dq[k] = NAN;
        for (int i = 0; i < 3; ++i) R1[i] = R2[i] = svI[i] = svJ[i] = svJP[i] = NAN;
        flags[0] = flags[1] = 0;
        return -1;
    }
    const int engaged = sa_tp_svf_gains(svI, sigma0_I, nu, gI) |
                        sa_tp_svf_gains(svJ, sigma0_J, nu, gJ);
    sa_filtered_pinv(3, n, UI, svI, VI, gI, XI);
    sa_filtered_pinv(3, n, UJ, svJ, VJ, gJ, XJ);
    /* eq. 41 */
    for (int i = 0; i < 3; ++i) {
        ISw[i] = IS[3 * i] * w_b[0] + IS[3 * i + 1] * w_b[1] + IS[3 * i + 2] * w_b[2];
        JSw[i] = JS[3 * i] * w_b[0] + JS[3 * i + 1] * w_b[1] + JS[3 * i + 2] * w_b[2];
        b[i] = L0[i] - ISw[i];
        xC[i] = x_dot[i] - x0_dot[i] - JSw[i];
    }
    sa_tp_muln3(n, XI, b, dqb);
    sa_tp_muln3(n, XJ, xC, dqe);
    sa_tp_mul3n(n, IM, dqe, t);
    sa_tp_muln3(n, XI, t, c);
    for (int k = 0; k < n; ++k) dq[k] = dqb[k] + dqe[k] - c[k];
    /* residuals (notes E17-E18) */
    sa_tp_mul3n(n, IM, dq, t);
    sa_tp_mul3n(n, JM, dq, y);
    for (int i = 0; i < 3; ++i) {
        R1[i] = ISw[i] - L0[i] + t[i];
        R2[i] = x_dot[i] - JSw[i] - y[i] - x0_dot[i];
    }
    /* J_M P, P = I - V_r V_r^T (exact projector from the SVD of I_M) */
    const double smax = svI[0] > 1e-300 ? svI[0] : 1e-300;
    int r = 0;
    for (int k = 0; k < 3; ++k)
        if (svI[k] > 1e-12 * smax) ++r;
    for (int i = 0; i < 3; ++i) {
        const double *jm = JM + n * i;
        double *row = JMP + n * i;
        for (int j = 0; j < n; ++j) row[j] = jm[j];
        for (int k = 0; k < r; ++k) {
            const double *v = VI + n * k;
            double d = 0.0;
            for (int j = 0; j < n; ++j) d += jm[j] * v[j];
            for (int j = 0; j < n; ++j) row[j] -= d * v[j];
        }
    }
    /* JMP is finite here (IM, JM are). Its rank is at most n - r, so for small n some rows are
     * rounding noise, and when they span fewer dimensions than their number (e.g. an exactly
     * zero column) the Jacobi iteration may stall on the negligible rows and report -1 after
     * SA_MAX_SWEEPS: the singular values of that last iterate are still accurate to
     * ~eps s_max (only negligible rows are not mutually orthogonal), so they are used.
     * UJ, VJ serve as scratch. */
    sa_svd(3, n, JMP, UJ, svJP, VJ);
    if (!(svJP[0] == svJP[0])) {
        flags[0] = flags[1] = 0;
        return -1;
    }
    /* planners.base.classify (notes E7) */
    int sing = 0;
    if (svI[2] <= rank_tol * svI[0] || svJ[2] <= rank_tol * svJ[0])
        sing = 1;
    else if (svJP[2] <= rank_tol * (svJ[0] > 1e-300 ? svJ[0] : 1e-300))
        sing = 2;
    flags[0] = sing;
    flags[1] = engaged;
    return 0;
}
