/* Small dense kernels for spacearm's hot paths, loaded with ctypes (see spacearm/_clib.py).
 *
 * The Python extension init below exists only so that setuptools builds this file into the
 * package; the functions are called through ctypes on preallocated numpy buffers.
 * Conventions: Pinocchio/Eigen matrices arrive column-major ("F"); spacearm's own outputs are
 * row-major ("C"). All quantities are SI, world (inertial) axes, about the system CoM.
 */
#include <Python.h>

static struct PyModuleDef kernels_module = {PyModuleDef_HEAD_INIT, "_kernels", NULL, -1, NULL};
PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&kernels_module); }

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

/* Momentum quantities of the free-floating robot (paper eqs. 4-7, ERRATA 1-4).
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
