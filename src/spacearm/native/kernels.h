/* The C kernels of kernels.c and svd.c, declared once: for kernels.c itself and for the C++
 * extension spacearm.native._pinfast, which is linked with the very same two C files
 * (build_pinfast.py) so that its fused paths run the arithmetic the ctypes paths run, bit for
 * bit. What each function computes is documented at its definition. */
#ifndef SPACEARM_KERNELS_H
#define SPACEARM_KERNELS_H

#ifdef __cplusplus
extern "C" {
#endif

void sa_fill_qpin(int n, const double *x, double *qpin);
double sa_inv3(const double *A, double *X);
void sa_momentum(int n, const double *Ag, const double *J, const double *Rb, const double *Rf,
                 const double *tf, const double *off, const double *com, const double *mask,
                 double M, double *IS, double *ISinv, double *IM, double *JS, double *JM,
                 double *JG, double *pe, double *rg, double *JTw, double *Avw);
void sa_base_velocity(int n, const double *ISinv, const double *IM, const double *JTw,
                      const double *Avw, double M, const double *P, const double *L,
                      const double *dq, double *v, double *w);
void sa_momentum_PL(int n, double M, const double *Avw, const double *JTw, const double *IS,
                    const double *IM, const double *v, const double *w, const double *dq,
                    double *P, double *L);
int sa_central_refs(double t, const double *par, const double *p0, const double *d,
                    const double *rotvec, const double *q0, const double *p_ee,
                    const double *q, double *head, double *err);
double sa_central_post(int n, const double *dq_plan, const double *lim, double *dq,
                       const double *ISinv, const double *IM, const double *JTw,
                       const double *Avw, double M, const double *P, const double *L,
                       double *v, double *w, double *head);
double sa_engage_tol(void);
int sa_tprns_svf(int n, const double *IS, const double *IM, const double *JS, const double *JM,
                 const double *w_b, const double *x_dot, const double *L0, const double *x0_dot,
                 double sigma0_I, double sigma0_J, double nu, double rank_tol, double *dq,
                 double *R1, double *R2, double *svI, double *svJ, double *svJP, int *flags);
int sa_svd(int m, int n, const double *A, double *U, double *S, double *Vt);
void sa_svd2(int m, int n, const double *A1, double *U1, double *S1, double *Vt1,
             const double *A2, double *U2, double *S2, double *Vt2, int *rc);
void sa_filtered_pinv(int m, int n, const double *U, const double *S, const double *Vt,
                      const double *gain, double *X);

#ifdef __cplusplus
}
#endif

#endif
