// spacearm.native._pinfast: the free-floating CF4 forward-dynamics step (and the joint servo) in C++.
//
// A CPython extension (plain C API, buffer protocol; no pybind11 / boost.python) over
// Pinocchio's C++ API. It mirrors, operation for operation, the Python hot path
// ``spacearm.plant.dynamics.FreeFloatingDynamics.advance`` (CF4 of Celledoni, Marthinsen and
// Owren, 4 ABA + 5 exponentials per step; see that module's docstring for the scheme) and
// ``spacearm.control.servo.JointServo.step``, so that both paths agree to rounding (~1e-15 per step).
//
//   Engine(urdf_xml)                            free-flyer root, gravity zero
//   .advance(q, v, tau, dt, nsteps=1, fb=None)  nsteps CF4 steps in place on q (7+n), v (6+n)
//   .run_ticks(q, v, tau_state, q_cmd, q_ref, dq_ref, tau_ff, kp, kd, limit, alpha, dt,
//              substeps, servo_dt, t_cycle, tick0, nticks, servo_last, max_rate, fb)
//                                               the offline loop between two control cycles
//                                               (per tick: dynamics, then q_cmd and servo)
//   .publish(q, v, x, max_rate2, max_rate) -> int  the State vector and DynamicsTask's checks
//   .computed_torque(x, q_ref, dq_ref, ddq_ref, kp, kd, out) -> bool (all finite)
//                                               ComputedTorque.torque at the State vector x
//   .nq, .nv, .n
//   servo_tick(tau_state, q, dq, q_cmd, q_ref, dq_ref, tau_ff, kp, kd, limit, alpha, t,
//              t_cycle)                         JointTask's per-tick command and servo
//   ZeroMomentum(momentum).integrate / .task_matrices / .task_logdets
//                                               the global planner's zero-momentum path and
//                                               its task matrices (planners/optimal)
//
// The servo command and servo are the operations of spacearm.runners.tasks.JointTask.step and
// JointServo.step in their order, one rounding each (the build passes -ffp-contract=off), so
// the fused offline loop (run_ticks) and the per-tick path (servo_tick) agree bit for bit.
//
// Buffers: C-contiguous float64 (format 'd'); q, v and tau_state writable. ``tau`` is n joint
// torques (N m), ``fb`` the world base wrench [F, T] (6), rotated into the base frame at every
// stage. Every argument is checked before anything is written. Not thread-safe (one Data per
// Engine); the GIL is held throughout.
//
// Build: see build_pinfast.py at the repository root (needs the defines of Pinocchio's cmake
// config: PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION, PINOCCHIO_WITH_URDFDOM, ... so that ABA and
// integrate come from libpinocchio_default, i.e. the very code that the Python bindings run).

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <cmath>
#include <cstring>
#include <deque>
#include <exception>
#include <algorithm>
#include <new>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <Eigen/LU>

#include "pinocchio/algorithm/aba.hpp"
#include "pinocchio/algorithm/centroidal.hpp"
#include "pinocchio/algorithm/crba.hpp"
#include "pinocchio/algorithm/rnea.hpp"
#include "pinocchio/algorithm/joint-configuration.hpp"
#include "pinocchio/multibody.hpp"
#include "pinocchio/parsers/urdf.hpp"

#include "kernels.h"

namespace {

using Eigen::VectorXd;
typedef Eigen::Ref<const VectorXd> CRef;

// servo: y <- y + alpha (clip(kp (q_cmd - q) + kd (dq_cmd - dq) + ff) - y), the operations
// of JointServo.step in its order (one rounding each; built with -ffp-contract=off)
inline void servo_core(
  int n,
  double * y,
  const double * qj,
  const double * dqj,
  const double * qc,
  const double * dqc,
  const double * ff,
  const double * kp,
  const double * kd,
  const double * lim,
  double alpha)
{
  for (int i = 0; i < n; ++i)
  {
    double ui = qc[i] - qj[i];
    ui *= kp[i];
    double ei = dqc[i] - dqj[i];
    ei *= kd[i];
    ui += ei;
    if (ff)
      ui += ff[i];
    if (ui > lim[i]) // np.minimum / np.maximum (NaN stays NaN)
      ui = lim[i];
    if (ui < -lim[i])
      ui = -lim[i];
    ui -= y[i];
    ui *= alpha;
    y[i] += ui;
  }
}

// q_cmd = dq_ref * (t - t_cycle) + q_ref, as JointTask.step (np.multiply then +=)
inline void servo_command(
  int n, double * out, const double * q_ref, const double * dq_ref, double t, double t_cycle)
{
  const double c = t - t_cycle;
  for (int i = 0; i < n; ++i)
  {
    double a = dq_ref[i] * c;
    out[i] = a + q_ref[i];
  }
}

inline bool vec_suspicious(int n, const double * y)
{
  for (int i = 0; i < n; ++i)
    if (!(std::fabs(y[i]) <= 1e150))
      return true;
  return false;
}

struct Engine
{
  pinocchio::Model model;
  pinocchio::Data data;
  int nq = 0, nv = 0, n = 0;
  VectorXd q0, Y2, Y3, Y4, Y5, qout;        // nq
  VectorXd v0, tf, hv, V, tmp, K0, K1, K2;  // nv
  VectorXd u, e;                            // n (servo)
  VectorXd cq, cv, ca;                      // computed torque: q (nq), v, [0; a] (nv)
  VectorXd xs;                              // a State vector (13 + 2n)

  explicit Engine(const std::string & xml)
  {
    pinocchio::urdf::buildModelFromXML(xml, pinocchio::JointModelFreeFlyer(), model);
    model.gravity.setZero();
    data = pinocchio::Data(model);
    nq = model.nq;
    nv = model.nv;
    n = nv - 6;
    for (VectorXd * x : {&q0, &Y2, &Y3, &Y4, &Y5, &qout})
      x->setZero(nq);
    for (VectorXd * x : {&v0, &tf, &hv, &V, &tmp, &K0, &K1, &K2})
      x->setZero(nv);
    u.setZero(n);
    e.setZero(n);
    cq.setZero(nq);
    cv.setZero(nv);
    ca.setZero(nv);
    xs.setZero(13 + 2 * n);
  }

  // ComputedTorque.torque: from the State vector x (13 + 2n) and the references, the
  // joint-space computed torque tau = r_m - (H_bm^T H_b^-1) r_b (CRBA, inverse of the
  // composite inertia at the base, RNEA with zero base acceleration) into out (n).
  void computed_torque(
    const double * x,
    const double * q_ref,
    const double * dq_ref,
    const double * ddq_ref,
    const double * kp,
    const double * kd,
    double * out)
  {
    // State [p, w, x, y, z, q | v_world, w_world, dq] -> Pinocchio q [p, x, y, z, w, q], v
    for (int i = 0; i < 3; ++i)
      cq[i] = x[i];
    cq[3] = x[4];
    cq[4] = x[5];
    cq[5] = x[6];
    cq[6] = x[3];
    for (int i = 0; i < n; ++i)
      cq[7 + i] = x[7 + i];
    Eigen::Quaterniond Q(cq[6], cq[3], cq[4], cq[5]);
    if (std::fabs(Q.norm() - 1.0) > 1e-15)
    {
      Q.normalize();
      cq[3] = Q.x();
      cq[4] = Q.y();
      cq[5] = Q.z();
      cq[6] = Q.w();
    }
    const Eigen::Matrix3d R = Q.toRotationMatrix();
    const Eigen::Map<const Eigen::Vector3d> vw(x + 7 + n), ww(x + 10 + n);
    cv.head<3>().noalias() = R.transpose() * vw;
    cv.segment<3>(3).noalias() = R.transpose() * ww;
    const double * dq = x + 13 + n;
    for (int i = 0; i < n; ++i)
    {
      cv[6 + i] = dq[i];
      double ai = dq_ref[i] - dq[i];
      ai *= kd[i];
      double ei = q_ref[i] - cq[7 + i];
      ei *= kp[i];
      ai += ei;
      ai += ddq_ref[i];
      ca[6 + i] = ai;
    }
    ca.head<6>().setZero();
    pinocchio::crba(model, data, CRef(cq), pinocchio::Convention::LOCAL);
    const Eigen::Matrix<double, 6, 6> Yinv = data.Ycrb[1].inverse();
    const Eigen::MatrixXd G = data.M.block(0, 6, 6, n).transpose() * Yinv;
    const VectorXd & r = pinocchio::rnea(model, data, CRef(cq), CRef(cv), CRef(ca));
    Eigen::Map<VectorXd>(out, n).noalias() = r.tail(n) - G * r.head<6>();
  }

  // ABA: by default through the instantiation exported by libpinocchio_default
  // (Ref<const VectorXd>, the code the Python bindings run); with SPACEARM_PINFAST_LOCAL_ABA,
  // instantiated here from the headers (VectorXd arguments), so this file's flags apply.
  const VectorXd & aba(const VectorXd & q, const VectorXd & v)
  {
#ifdef SPACEARM_PINFAST_LOCAL_ABA
    return pinocchio::aba(model, data, q, v, tf, pinocchio::Convention::WORLD);
#else
    return pinocchio::aba(
      model, data, CRef(q), CRef(v), CRef(tf), pinocchio::Convention::WORLD);
#endif
  }

  // integrate(q, w) -> out (the VectorXd instantiation exported by the library).
  void integ(const VectorXd & q, const VectorXd & w, VectorXd & out)
  {
    pinocchio::integrate(model, q, w, out);
  }

  // base-frame wrench [R^T F, R^T T] at configuration q into tf[0:6]
  void wrench(const VectorXd & q, const double * W)
  {
    const Eigen::Map<const Eigen::Quaterniond> Q(q.data() + 3);
    const Eigen::Matrix3d R = Q.toRotationMatrix();
    const Eigen::Map<const Eigen::Vector3d> F(W), T(W + 3);
    tf.head<3>().noalias() = R.transpose() * F;
    tf.segment<3>(3).noalias() = R.transpose() * T;
  }

  // One CF4 step of length h on (q0, v0); result in (qout, v0). tf[6:] holds the torques.
  void cf4(double h, const double * W)
  {
    const double hh = 0.5 * h;
    // rows of FreeFloatingDynamics._C
    const double c00 = 1.0 / 3.0, c01 = 2.0 / 3.0, c02 = 1.0 / 3.0, c03 = h / 6.0;
    const double c10 = h / 6.0, c11 = h / 6.0, c12 = -h / 12.0;
    const double c20 = h / 6.0, c21 = h / 6.0, c22 = h / 4.0;
    if (W)
      wrench(q0, W);
    else
      tf.head<6>().setZero();
    {
      const VectorXd & a = aba(q0, v0);
      hv = v0 * hh;
      integ(q0, hv, Y2);
      K0 = hh * a;
    }
    V = v0 + K0; // V2
    if (W)
      wrench(Y2, W);
    {
      const VectorXd & a = aba(Y2, V);
      tmp = V * hh;
      integ(q0, tmp, Y3);
      K1 = hh * a;
    }
    V = v0 + K1; // V3
    if (W)
      wrench(Y3, W);
    {
      const VectorXd & a = aba(Y3, V);
      tmp = V * h - hv;
      integ(Y2, tmp, Y4);
      K2 = h * a;
    }
    V = v0 + K2; // V4
    if (W)
      wrench(Y4, W);
    const VectorXd & K3 = aba(Y4, V);
    // D1, D2 (configuration increments), then D0 (velocity increment)
    tmp = hv + (c10 * K0 + c11 * K1 + c12 * K2);
    integ(q0, tmp, Y5);
    tmp = hv + (c20 * K0 + c21 * K1 + c22 * K2);
    integ(Y5, tmp, qout);
    V = c00 * K0 + c01 * K1 + c02 * K2 + c03 * K3;
    v0 += V;
  }

  // servo on the measured q = q0[7:], dq = v0[6:] (see servo_core)
  void servo(
    double * y,
    const double * qc,
    const double * dqc,
    const double * ff,
    const double * kp,
    const double * kd,
    const double * lim,
    double alpha)
  {
    servo_core(n, y, q0.data() + 7, v0.data() + 6, qc, dqc, ff, kp, kd, lim, alpha);
  }

  // The State vector x (13 + 2n) of (q0, v0): [p, w, x, y, z, q | R v_lin, R v_ang, dq]
  // (DynamicsTask._publish), and its fault code: 1 when sum x_i^2 is not finite, 2 when
  // sum dq_i^2 > max_rate2 and max |dq_i| > max_rate, else 0.
  int state_x(double * x, double max_rate2, double max_rate) const
  {
    for (int i = 0; i < 3; ++i)
      x[i] = q0[i];
    x[3] = q0[6];
    x[4] = q0[3];
    x[5] = q0[4];
    x[6] = q0[5];
    for (int i = 0; i < n; ++i)
      x[7 + i] = q0[7 + i];
    const Eigen::Map<const Eigen::Quaterniond> Q(q0.data() + 3);
    const Eigen::Matrix3d R = Q.toRotationMatrix();
    Eigen::Map<Eigen::Vector3d>(x + 7 + n).noalias() = R * v0.head<3>();
    Eigen::Map<Eigen::Vector3d>(x + 10 + n).noalias() = R * v0.segment<3>(3);
    const double * dq = v0.data() + 6;
    for (int i = 0; i < n; ++i)
      x[13 + n + i] = dq[i];
    double ss = 0.0;
    for (int i = 0; i < 13 + 2 * n; ++i)
    {
      double xi = x[i] * x[i];
      ss += xi;
    }
    if (!std::isfinite(ss))
      return 1;
    double s2 = 0.0, mx = 0.0;
    for (int i = 0; i < n; ++i)
    {
      double d2 = dq[i] * dq[i];
      s2 += d2;
      const double a = std::fabs(dq[i]);
      if (a > mx)
        mx = a;
    }
    if (s2 > max_rate2 && mx > max_rate)
      return 2;
    return 0;
  }
};

typedef struct
{
  PyObject_HEAD Engine * eng;
} EngineObject;

PyTypeObject EngineType = {PyVarObject_HEAD_INIT(nullptr, 0)};

// ---- buffers ------------------------------------------------------------------------------
struct Buf
{
  Py_buffer view;
  bool held = false;
  ~Buf()
  {
    if (held)
      PyBuffer_Release(&view);
  }
  double * ptr() const { return static_cast<double *>(view.buf); }
};

// A C-contiguous float64 buffer of exactly `len` items; returns false with an exception set.
bool get_buf(PyObject * obj, Buf & b, Py_ssize_t len, bool writable, const char * name)
{
  int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
  if (PyObject_GetBuffer(obj, &b.view, flags) != 0)
  {
    PyErr_Format(
      PyExc_TypeError, "%s must be a C-contiguous%s float64 buffer", name,
      writable ? " writable" : "");
    return false;
  }
  b.held = true;
  const char * f = b.view.format;
  if (f && (f[0] == '<' || f[0] == '=' || f[0] == '@'))
    ++f;
  if (b.view.itemsize != 8 || !f || std::strcmp(f, "d") != 0)
  {
    PyErr_Format(PyExc_TypeError, "%s must be float64 (format 'd')", name);
    return false;
  }
  if (b.view.len != len * 8)
  {
    PyErr_Format(
      PyExc_ValueError, "%s must have %zd elements (got %zd)", name, len, b.view.len / 8);
    return false;
  }
  return true;
}

bool get_double(PyObject * o, double & x, const char * name)
{
  x = PyFloat_AsDouble(o);
  if (x == -1.0 && PyErr_Occurred())
  {
    PyErr_Format(PyExc_TypeError, "%s must be a float", name);
    return false;
  }
  return true;
}

bool get_nsteps(PyObject * o, long & k)
{
  k = PyLong_AsLong(o);
  if (k == -1 && PyErr_Occurred())
    return false;
  if (k < 0)
  {
    PyErr_SetString(PyExc_ValueError, "step counts must be >= 0");
    return false;
  }
  return true;
}

// ---- methods ------------------------------------------------------------------------------
PyObject * Engine_advance(EngineObject * self, PyObject * const * args, Py_ssize_t nargs)
{
  if (nargs < 4 || nargs > 6)
  {
    PyErr_SetString(PyExc_TypeError, "advance(q, v, tau, dt, nsteps=1, fb=None)");
    return nullptr;
  }
  Engine & E = *self->eng;
  Buf bq, bv, bt, bf;
  double h;
  long k = 1;
  if (
    !get_buf(args[0], bq, E.nq, true, "q") || !get_buf(args[1], bv, E.nv, true, "v")
    || !get_buf(args[2], bt, E.n, false, "tau") || !get_double(args[3], h, "dt"))
    return nullptr;
  if (nargs > 4 && !get_nsteps(args[4], k))
    return nullptr;
  const double * W = nullptr;
  if (nargs > 5 && args[5] != Py_None)
  {
    if (!get_buf(args[5], bf, 6, false, "fb"))
      return nullptr;
    W = bf.ptr();
  }
  if (!(h > 0.0))
  {
    PyErr_SetString(PyExc_ValueError, "dt must be positive");
    return nullptr;
  }
  try
  {
    E.q0 = Eigen::Map<const VectorXd>(bq.ptr(), E.nq);
    E.v0 = Eigen::Map<const VectorXd>(bv.ptr(), E.nv);
    E.tf.tail(E.n) = Eigen::Map<const VectorXd>(bt.ptr(), E.n);
    for (long s = 0; s < k; ++s)
    {
      E.cf4(h, W);
      E.q0.swap(E.qout);
    }
    Eigen::Map<VectorXd>(bq.ptr(), E.nq) = E.q0;
    Eigen::Map<VectorXd>(bv.ptr(), E.nv) = E.v0;
  }
  catch (const std::exception & ex)
  {
    PyErr_SetString(PyExc_RuntimeError, ex.what());
    return nullptr;
  }
  Py_RETURN_NONE;
}

// run_ticks(q, v, tau_state, q_cmd, q_ref, dq_ref, tau_ff, kp, kd, limit, alpha, dt,
//           substeps, servo_dt, t_cycle, tick0, nticks, servo_last, max_rate2, max_rate, fb)
// The offline loop between two control cycles, command held: for ticks tick0 .. tick0 +
// nticks - 1, [substeps CF4 steps holding tau_state] then [q_cmd at t = tick servo_dt and the
// servo on the new state], the servo skipped on the last tick unless servo_last. Stops right
// after a tick's dynamics when its state faults (state_x, the check of publish), or before
// keeping a servo output that might fault (an entry non-finite or beyond 1e150: tau_state
// then restored), so that the caller's checks decide that tick. Returns (ticks whose
// dynamics ran, ticks whose servo ran).
PyObject * Engine_run_ticks(EngineObject * self, PyObject * const * args, Py_ssize_t nargs)
{
  if (nargs != 21)
  {
    PyErr_SetString(
      PyExc_TypeError, "run_ticks(q, v, tau_state, q_cmd, q_ref, dq_ref, tau_ff, kp, kd, "
                       "limit, alpha, dt, substeps, servo_dt, t_cycle, tick0, nticks, "
                       "servo_last, max_rate2, max_rate, fb)");
    return nullptr;
  }
  Engine & E = *self->eng;
  const int n = E.n;
  Buf bq, bv, by, bqc, bqr, bdqr, bff, bkp, bkd, blim, bf;
  double alpha, h, servo_dt, t_cycle, max_rate2, max_rate;
  long sub = 1, tick0 = 0, k = 0;
  if (
    !get_buf(args[0], bq, E.nq, true, "q") || !get_buf(args[1], bv, E.nv, true, "v")
    || !get_buf(args[2], by, n, true, "tau_state") || !get_buf(args[3], bqc, n, true, "q_cmd")
    || !get_buf(args[4], bqr, n, false, "q_ref") || !get_buf(args[5], bdqr, n, false, "dq_ref"))
    return nullptr;
  const double * ff = nullptr;
  if (args[6] != Py_None)
  {
    if (!get_buf(args[6], bff, n, false, "tau_ff"))
      return nullptr;
    ff = bff.ptr();
  }
  if (
    !get_buf(args[7], bkp, n, false, "kp") || !get_buf(args[8], bkd, n, false, "kd")
    || !get_buf(args[9], blim, n, false, "limit") || !get_double(args[10], alpha, "alpha")
    || !get_double(args[11], h, "dt") || !get_nsteps(args[12], sub)
    || !get_double(args[13], servo_dt, "servo_dt") || !get_double(args[14], t_cycle, "t_cycle")
    || !get_nsteps(args[15], tick0) || !get_nsteps(args[16], k))
    return nullptr;
  const int servo_last = PyObject_IsTrue(args[17]);
  if (
    servo_last < 0 || !get_double(args[18], max_rate2, "max_rate2")
    || !get_double(args[19], max_rate, "max_rate"))
    return nullptr;
  const double * W = nullptr;
  if (args[20] != Py_None)
  {
    if (!get_buf(args[20], bf, 6, false, "fb"))
      return nullptr;
    W = bf.ptr();
  }
  if (!(h > 0.0))
  {
    PyErr_SetString(PyExc_ValueError, "dt must be positive");
    return nullptr;
  }
  long ndyn = 0, nservo = 0;
  try
  {
    double * y = by.ptr();
    double * qc = bqc.ptr();
    E.q0 = Eigen::Map<const VectorXd>(bq.ptr(), E.nq);
    E.v0 = Eigen::Map<const VectorXd>(bv.ptr(), E.nv);
    for (long s = 0; s < k; ++s)
    {
      E.tf.tail(n) = Eigen::Map<const VectorXd>(y, n);
      for (long j = 0; j < sub; ++j)
      {
        E.cf4(h, W);
        E.q0.swap(E.qout);
      }
      ++ndyn;
      if (E.state_x(E.xs.data(), max_rate2, max_rate) || (s == k - 1 && !servo_last))
        break;
      const double t = static_cast<double>(tick0 + s) * servo_dt;
      servo_command(n, qc, bqr.ptr(), bdqr.ptr(), t, t_cycle);
      std::memcpy(E.u.data(), y, sizeof(double) * n);
      E.servo(y, qc, bdqr.ptr(), ff, bkp.ptr(), bkd.ptr(), blim.ptr(), alpha);
      if (vec_suspicious(n, y))
      {
        std::memcpy(y, E.u.data(), sizeof(double) * n);
        break;
      }
      ++nservo;
    }
    Eigen::Map<VectorXd>(bq.ptr(), E.nq) = E.q0;
    Eigen::Map<VectorXd>(bv.ptr(), E.nv) = E.v0;
  }
  catch (const std::exception & ex)
  {
    PyErr_SetString(PyExc_RuntimeError, ex.what());
    return nullptr;
  }
  return Py_BuildValue("ll", ndyn, nservo);
}

// publish(q, v, x, max_rate2, max_rate) -> fault code: the State vector of (q, v) into x
PyObject * Engine_publish(EngineObject * self, PyObject * const * args, Py_ssize_t nargs)
{
  if (nargs != 5)
  {
    PyErr_SetString(PyExc_TypeError, "publish(q, v, x, max_rate2, max_rate)");
    return nullptr;
  }
  Engine & E = *self->eng;
  Buf bq, bv, bx;
  double m2, m;
  if (
    !get_buf(args[0], bq, E.nq, false, "q") || !get_buf(args[1], bv, E.nv, false, "v")
    || !get_buf(args[2], bx, 13 + 2 * E.n, true, "x") || !get_double(args[3], m2, "max_rate2")
    || !get_double(args[4], m, "max_rate"))
    return nullptr;
  E.q0 = Eigen::Map<const VectorXd>(bq.ptr(), E.nq);
  E.v0 = Eigen::Map<const VectorXd>(bv.ptr(), E.nv);
  return PyLong_FromLong(E.state_x(bx.ptr(), m2, m));
}

// computed_torque(x, q_ref, dq_ref, ddq_ref, kp, kd, out) -> all finite (bool)
PyObject * Engine_computed_torque(EngineObject * self, PyObject * const * args, Py_ssize_t nargs)
{
  if (nargs != 7)
  {
    PyErr_SetString(
      PyExc_TypeError, "computed_torque(x, q_ref, dq_ref, ddq_ref, kp, kd, out)");
    return nullptr;
  }
  Engine & E = *self->eng;
  const int n = E.n;
  Buf bx, bqr, bdqr, bddqr, bkp, bkd, bo;
  if (
    !get_buf(args[0], bx, 13 + 2 * n, false, "x") || !get_buf(args[1], bqr, n, false, "q_ref")
    || !get_buf(args[2], bdqr, n, false, "dq_ref")
    || !get_buf(args[3], bddqr, n, false, "ddq_ref") || !get_buf(args[4], bkp, n, false, "kp")
    || !get_buf(args[5], bkd, n, false, "kd") || !get_buf(args[6], bo, n, true, "out"))
    return nullptr;
  try
  {
    E.computed_torque(
      bx.ptr(), bqr.ptr(), bdqr.ptr(), bddqr.ptr(), bkp.ptr(), bkd.ptr(), bo.ptr());
  }
  catch (const std::exception & ex)
  {
    PyErr_SetString(PyExc_RuntimeError, ex.what());
    return nullptr;
  }
  const double * o = bo.ptr();
  for (int i = 0; i < n; ++i)
    if (!std::isfinite(o[i]))
      Py_RETURN_FALSE;
  Py_RETURN_TRUE;
}

// servo_tick(tau_state, q, dq, q_cmd, q_ref, dq_ref, tau_ff, kp, kd, limit, alpha, t, t_cycle)
// One servo period as JointTask.step: q_cmd = dq_ref (t - t_cycle) + q_ref (written), then the
// servo on the measured q, dq (tau_state updated in place). The very code run_ticks runs.
PyObject * mod_servo_tick(PyObject *, PyObject * const * args, Py_ssize_t nargs)
{
  if (nargs != 13)
  {
    PyErr_SetString(
      PyExc_TypeError, "servo_tick(tau_state, q, dq, q_cmd, q_ref, dq_ref, tau_ff, kp, kd, "
                       "limit, alpha, t, t_cycle)");
    return nullptr;
  }
  Py_ssize_t n = 0;
  {
    Buf probe; // the size of tau_state (released at once)
    if (PyObject_GetBuffer(args[0], &probe.view, PyBUF_SIMPLE) != 0)
    {
      PyErr_SetString(PyExc_TypeError, "tau_state must be a float64 buffer");
      return nullptr;
    }
    probe.held = true;
    n = probe.view.len / 8;
  }
  Buf by;
  Buf bq, bdq, bqc, bqr, bdqr, bff, bkp, bkd, blim;
  double alpha, t, t_cycle;
  if (
    !get_buf(args[0], by, n, true, "tau_state") || !get_buf(args[1], bq, n, false, "q")
    || !get_buf(args[2], bdq, n, false, "dq") || !get_buf(args[3], bqc, n, true, "q_cmd")
    || !get_buf(args[4], bqr, n, false, "q_ref") || !get_buf(args[5], bdqr, n, false, "dq_ref"))
    return nullptr;
  const double * ff = nullptr;
  if (args[6] != Py_None)
  {
    if (!get_buf(args[6], bff, n, false, "tau_ff"))
      return nullptr;
    ff = bff.ptr();
  }
  if (
    !get_buf(args[7], bkp, n, false, "kp") || !get_buf(args[8], bkd, n, false, "kd")
    || !get_buf(args[9], blim, n, false, "limit") || !get_double(args[10], alpha, "alpha")
    || !get_double(args[11], t, "t") || !get_double(args[12], t_cycle, "t_cycle"))
    return nullptr;
  servo_command(static_cast<int>(n), bqc.ptr(), bqr.ptr(), bdqr.ptr(), t, t_cycle);
  servo_core(
    static_cast<int>(n), by.ptr(), bq.ptr(), bdq.ptr(), bqc.ptr(), bdqr.ptr(), ff, bkp.ptr(),
    bkd.ptr(), blim.ptr(), alpha);
  Py_RETURN_NONE;
}

// ==== bound arrays ==========================================================================
// The fused paths below keep pointers into numpy arrays that the Python side owns and keeps
// (the workspace's, the planner result's, the tasks' and the bus's arrays). Each pointer is
// taken from a Py_buffer held for the object's lifetime, so the array can neither be freed nor
// resized under it.
struct Holder
{
  std::deque<Py_buffer> views;
  std::vector<PyObject *> refs;
  Holder() = default;
  Holder(const Holder &) = delete;
  Holder & operator=(const Holder &) = delete;
  ~Holder()
  {
    for (Py_buffer & v : views)
      PyBuffer_Release(&v);
    for (PyObject * r : refs)
      Py_XDECREF(r);
  }
  PyObject * keep(PyObject * o)
  {
    Py_XINCREF(o);
    refs.push_back(o);
    return o;
  }
  // a C-contiguous buffer of `len` items of format `fmt` ('d' float64, 'q' int64, '?' bool)
  void * raw(PyObject * obj, Py_ssize_t len, bool writable, char fmt, const char * name)
  {
    Py_buffer v;
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &v, flags) != 0)
    {
      PyErr_Format(
        PyExc_TypeError, "%s must be a C-contiguous%s buffer", name, writable ? " writable" : "");
      return nullptr;
    }
    const char * f = v.format;
    if (f && (f[0] == '<' || f[0] == '=' || f[0] == '@'))
      ++f;
    char got = f ? f[0] : 0;
    if (fmt == 'q' && got == 'l' && v.itemsize == 8)
      got = 'q';
    const Py_ssize_t size = fmt == '?' ? 1 : 8;
    if (got != fmt || v.itemsize != size || (f && f[1] != 0))
    {
      PyBuffer_Release(&v);
      PyErr_Format(PyExc_TypeError, "%s must have format '%c'", name, fmt);
      return nullptr;
    }
    if (v.len != len * size)
    {
      PyBuffer_Release(&v);
      PyErr_Format(
        PyExc_ValueError, "%s must have %zd elements (got %zd)", name, len, v.len / size);
      return nullptr;
    }
    views.push_back(v);
    return v.buf;
  }
  // the array `key` of the dict `d` (nullptr with an exception; with `optional`, a missing key
  // or None gives nullptr without one)
  void * item(
    PyObject * d, const char * key, Py_ssize_t len, bool writable, char fmt = 'd',
    bool optional = false)
  {
    PyObject * o = PyDict_GetItemString(d, key);
    if (!o || o == Py_None)
    {
      if (!optional)
        PyErr_Format(PyExc_KeyError, "array '%s' missing", key);
      return nullptr;
    }
    return raw(o, len, writable, fmt, key);
  }
  double * d(PyObject * dict, const char * key, Py_ssize_t len, bool writable)
  {
    return static_cast<double *>(item(dict, key, len, writable));
  }
};

// a number of the dict `d` (false with an exception)
bool dict_num(PyObject * d, const char * key, double & out)
{
  PyObject * o = PyDict_GetItemString(d, key);
  if (!o)
  {
    PyErr_Format(PyExc_KeyError, "setting '%s' missing", key);
    return false;
  }
  out = PyFloat_AsDouble(o);
  return !(out == -1.0 && PyErr_Occurred());
}

bool dict_int(PyObject * d, const char * key, long & out)
{
  PyObject * o = PyDict_GetItemString(d, key);
  if (!o)
  {
    PyErr_Format(PyExc_KeyError, "setting '%s' missing", key);
    return false;
  }
  out = PyLong_AsLong(o);
  return !(out == -1 && PyErr_Occurred());
}

// numpy.linalg.LinAlgError (what the reference raises when an SVD fails)
PyObject * linalg_error()
{
  static PyObject * exc = nullptr;
  if (!exc)
  {
    PyObject * mod = PyImport_ImportModule("numpy.linalg");
    if (mod)
    {
      exc = PyObject_GetAttrString(mod, "LinAlgError");
      Py_DECREF(mod);
    }
    if (!exc)
    {
      PyErr_Clear();
      exc = PyExc_ArithmeticError;
      Py_INCREF(exc);
    }
  }
  return exc;
}

// ==== momentum quantities (spacearm.model.momentum.Workspace.compute) =======================
// The kernel path of Workspace.compute is: x -> Pinocchio q (sa_fill_qpin),
// computeJointJacobians + computeCentroidalMap (Python bindings -> libpinocchio_default), then
// sa_momentum on Ag, J, oMi[1], oMi[ee], com[0]. computeCentroidalMap alone already leaves
// every one of those fields as the pair leaves them: it runs the forward kinematics (oMi) and
// writes every column of J (oMi.act(S), the same operations as computeJointJacobians'
// forward step) before Ag and com[0]. So one library call and the same C kernel give the same
// numbers bit for bit (tests/parity/test_fast_momentum.py).
struct Momentum
{
  pinocchio::Model model;
  pinocchio::Data data;
  int n = 0, ee = 0;
  double off[3] = {0.0, 0.0, 0.0};
  std::vector<double> mask;
  double M = 0.0;
  VectorXd qpin;
  // the workspace's arrays (row-major): _x, I_S, I_S_inv, I_M, J_S, J_M, J_G, p_ee_world,
  // r_com_world, J_Tw, A_vw
  double *x = nullptr, *IS = nullptr, *ISinv = nullptr, *IM = nullptr, *JS = nullptr,
         *JM = nullptr, *JG = nullptr, *pe = nullptr, *rg = nullptr, *JTw = nullptr,
         *Avw = nullptr;
  Holder hold;

  int xsize() const { return 13 + 2 * n; }

  // the quantities at the State vector xin (13 + 2n), copied into the workspace's _x first
  void compute(const double * xin)
  {
    if (xin != x)
      std::memcpy(x, xin, sizeof(double) * xsize());
    sa_fill_qpin(n, x, qpin.data());
    pinocchio::computeCentroidalMap(model, data, qpin);
    const pinocchio::SE3 & Mb = data.oMi[1];
    const pinocchio::SE3 & Mf = data.oMi[ee];
    sa_momentum(
      n, data.Ag.data(), data.J.data(), Mb.rotation().data(), Mf.rotation().data(),
      Mf.translation().data(), off, data.com[0].data(), mask.data(), M, IS, ISinv, IM, JS, JM,
      JG, pe, rg, JTw, Avw);
  }
};

typedef struct
{
  PyObject_HEAD Momentum * core;
} MomentumObject;

PyTypeObject MomentumType = {PyVarObject_HEAD_INIT(nullptr, 0)};

// Momentum(urdf_xml, inertias, ee_joint, ee_offset, mask, total_mass, arrays). `inertias`
// (njoints x 13: mass, lever (3), the 3x3 rotational inertia at the CoM, row-major) replaces
// the parsed ones: the Python model's (SpaceRobot.model), whose end-effector frame was added
// with Model.addFrame, which appends the frame's (zero) inertia to its joint's - a sum that
// rounds - so that both paths see the very same numbers.
PyObject * Momentum_new(PyTypeObject * type, PyObject * args, PyObject *)
{
  const char * xml = nullptr;
  Py_ssize_t len = 0;
  int ee = 0;
  PyObject *ino, *offo, *masko, *arrays;
  double M;
  if (!PyArg_ParseTuple(args, "s#OiOOdO!", &xml, &len, &ino, &ee, &offo, &masko, &M,
                        &PyDict_Type, &arrays))
    return nullptr;
  MomentumObject * self = reinterpret_cast<MomentumObject *>(type->tp_alloc(type, 0));
  if (!self)
    return nullptr;
  Momentum * c = nullptr;
  try
  {
    c = self->core = new Momentum();
    pinocchio::urdf::buildModelFromXML(
      std::string(xml, static_cast<size_t>(len)), pinocchio::JointModelFreeFlyer(), c->model);
    c->model.gravity.setZero();
    c->data = pinocchio::Data(c->model);
  }
  catch (const std::exception & ex)
  {
    Py_DECREF(self);
    PyErr_Format(PyExc_ValueError, "Pinocchio cannot build the model: %s", ex.what());
    return nullptr;
  }
  c->n = c->model.nv - 6;
  const int n = c->n;
  if (n < 1 || c->model.nq != c->model.nv + 1 || ee < 1 || ee >= c->model.njoints)
  {
    Py_DECREF(self);
    PyErr_SetString(PyExc_ValueError, "a free flyer plus 1-dof joints and a valid ee joint");
    return nullptr;
  }
  c->ee = ee;
  c->qpin.setZero(c->model.nq);
  Holder tmp;
  const int nj = c->model.njoints;
  const double * in = static_cast<const double *>(tmp.raw(ino, 13 * nj, false, 'd', "inertias"));
  if (!in)
  {
    Py_DECREF(self);
    return nullptr;
  }
  for (int j = 0; j < nj; ++j)
  {
    const double * r = in + 13 * j;
    Eigen::Matrix3d I;
    I << r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11], r[12];
    c->model.inertias[j] = pinocchio::Inertia(
      r[0], Eigen::Vector3d(r[1], r[2], r[3]), pinocchio::Symmetric3(I));
  }
  const double * off = static_cast<const double *>(tmp.raw(offo, 3, false, 'd', "ee_offset"));
  const double * mask = off ? static_cast<const double *>(tmp.raw(masko, n, false, 'd', "mask"))
                            : nullptr;
  Holder & h = c->hold;
  if (
    !mask || !(c->x = h.d(arrays, "x", 13 + 2 * n, true))
    || !(c->IS = h.d(arrays, "I_S", 9, true)) || !(c->ISinv = h.d(arrays, "I_S_inv", 9, true))
    || !(c->IM = h.d(arrays, "I_M", 3 * n, true)) || !(c->JS = h.d(arrays, "J_S", 9, true))
    || !(c->JM = h.d(arrays, "J_M", 3 * n, true)) || !(c->JG = h.d(arrays, "J_G", 3 * n, true))
    || !(c->pe = h.d(arrays, "p_ee_world", 3, true))
    || !(c->rg = h.d(arrays, "r_com_world", 3, true))
    || !(c->JTw = h.d(arrays, "J_Tw", 3 * n, true)) || !(c->Avw = h.d(arrays, "A_vw", 9, true)))
  {
    Py_DECREF(self);
    return nullptr;
  }
  std::memcpy(c->off, off, sizeof c->off);
  c->mask.assign(mask, mask + n);
  c->M = M;
  return reinterpret_cast<PyObject *>(self);
}

// tp_dealloc of the fused types: each object owns its core (a C++ struct holding the bound
// arrays' buffers, released by its destructor)
template <class Obj>
void core_dealloc(Obj * self)
{
  delete self->core;
  self->core = nullptr;
  Py_TYPE(self)->tp_free(reinterpret_cast<PyObject *>(self));
}

// the State vector of `o`: a float64 buffer of 13 + 2n, or an object with one as `.x`
bool state_vector(PyObject * o, int n, Buf & b)
{
  static PyObject * name_x = PyUnicode_InternFromString("x");
  if (!PyObject_CheckBuffer(o))
  {
    PyObject * x = PyObject_GetAttr(o, name_x);
    if (!x)
      return false;
    const bool ok = get_buf(x, b, 13 + 2 * n, false, "state.x");
    Py_DECREF(x);
    return ok;
  }
  return get_buf(o, b, 13 + 2 * n, false, "x");
}

// compute(state): the momentum quantities at a State (or its vector x) into the bound arrays
PyObject * Momentum_compute(MomentumObject * self, PyObject * const * args, Py_ssize_t nargs)
{
  if (nargs != 1)
  {
    PyErr_SetString(PyExc_TypeError, "compute(state)");
    return nullptr;
  }
  Momentum & c = *self->core;
  Buf bx;
  if (!state_vector(args[0], c.n, bx))
    return nullptr;
  try
  {
    c.compute(bx.ptr());
  }
  catch (const std::exception & ex)
  {
    PyErr_SetString(PyExc_RuntimeError, ex.what());
    return nullptr;
  }
  Py_RETURN_NONE;
}

// ==== TP-RNS with SVF, fused with the momentum quantities (planners/tprns_native.py) ========
// The planner step of FastTPRNS (sa_tprns_svf on the workspace's I_S, I_M, J_S, J_M) after
// Momentum.compute, in one call: what ``ws.compute(state); planner.step(ws, w_b, x_dot)``
// computes, into the planner's PlanResult (arrays and the singularity / engaged attributes).
struct Tprns
{
  Momentum * mom = nullptr;
  int n = 0;
  double s0I = 0.0, s0J = 0.0, nu = 0.0;
  bool reactionless = false;
  PyObject * params = nullptr; // PlannerParams: rank_tol is read at every step
  PyObject * result = nullptr; // PlanResult
  double *dq = nullptr, *R1 = nullptr, *R2 = nullptr, *svI = nullptr, *svJ = nullptr,
         *svJP = nullptr;
  int flags[2] = {0, 0};
  Holder hold;

  // the step at the quantities in `mom`; L0, x0 may be null (zero); returns sa_tprns_svf's code
  int step(const double * w_b, const double * x_dot, const double * L0, const double * x0,
           double rank_tol)
  {
    static const double zero[3] = {0.0, 0.0, 0.0};
    const Momentum & m = *mom;
    return sa_tprns_svf(
      n, m.IS, m.IM, m.JS, m.JM, reactionless ? zero : w_b, x_dot, L0 ? L0 : zero,
      x0 ? x0 : zero, s0I, s0J, nu, rank_tol, dq, R1, R2, svI, svJ, svJP, flags);
  }

  bool rank_tol(double & out) const
  {
    static PyObject * name = PyUnicode_InternFromString("rank_tol");
    PyObject * o = PyObject_GetAttr(params, name);
    if (!o)
      return false;
    out = PyFloat_AsDouble(o);
    Py_DECREF(o);
    return !(out == -1.0 && PyErr_Occurred());
  }

  // the flags into the result object (as FastTPRNS.step sets them)
  bool publish() const
  {
    static PyObject * n_sing = PyUnicode_InternFromString("singularity");
    static PyObject * n_eng = PyUnicode_InternFromString("inverse_engaged");
    PyObject * s = PyLong_FromLong(flags[0]);
    if (!s)
      return false;
    const int rc = PyObject_SetAttr(result, n_sing, s);
    Py_DECREF(s);
    return rc == 0 && PyObject_SetAttr(result, n_eng, flags[1] ? Py_True : Py_False) == 0;
  }
};

typedef struct
{
  PyObject_HEAD Tprns * core;
} TprnsObject;

PyTypeObject TprnsType = {PyVarObject_HEAD_INIT(nullptr, 0)};

// Tprns(momentum, sigma0_I, sigma0_J, nu, reactionless, params, result, arrays)
PyObject * Tprns_new(PyTypeObject * type, PyObject * args, PyObject *)
{
  PyObject *momo, *params, *result, *arrays;
  double s0I, s0J, nu;
  int reactionless;
  if (!PyArg_ParseTuple(args, "O!dddpOOO!", &MomentumType, &momo, &s0I, &s0J, &nu,
                        &reactionless, &params, &result, &PyDict_Type, &arrays))
    return nullptr;
  TprnsObject * self = reinterpret_cast<TprnsObject *>(type->tp_alloc(type, 0));
  if (!self)
    return nullptr;
  Tprns * c = self->core = new Tprns();
  c->mom = reinterpret_cast<MomentumObject *>(c->hold.keep(momo))->core;
  c->n = c->mom->n;
  if (c->n < 3 || c->n > 32)
  {
    Py_DECREF(self);
    PyErr_SetString(PyExc_ValueError, "the TP-RNS kernel needs 3 <= n <= 32");
    return nullptr;
  }
  c->s0I = s0I;
  c->s0J = s0J;
  c->nu = nu;
  c->reactionless = reactionless != 0;
  c->params = c->hold.keep(params);
  c->result = c->hold.keep(result);
  Holder & h = c->hold;
  const int n = c->n;
  if (
    !(c->dq = h.d(arrays, "dq", n, true)) || !(c->R1 = h.d(arrays, "R1", 3, true))
    || !(c->R2 = h.d(arrays, "R2", 3, true)) || !(c->svI = h.d(arrays, "sv_I_M", 3, true))
    || !(c->svJ = h.d(arrays, "sv_J_M", 3, true))
    || !(c->svJP = h.d(arrays, "sv_J_M_P", 3, true)))
  {
    Py_DECREF(self);
    return nullptr;
  }
  return reinterpret_cast<PyObject *>(self);
}

PyObject * tprns_finish(Tprns & c, int rc)
{
  if (rc < 0)
  {
    PyErr_SetString(linalg_error(), "SVD did not converge (non-finite input?)");
    return nullptr;
  }
  if (!c.publish())
    return nullptr;
  Py_INCREF(c.result);
  return c.result;
}

// plan(state, w_b, x_dot) -> result: Momentum.compute(state), then the step with L0 = x0 = 0
PyObject * Tprns_plan(TprnsObject * self, PyObject * const * args, Py_ssize_t nargs)
{
  if (nargs != 3)
  {
    PyErr_SetString(PyExc_TypeError, "plan(state, w_b, x_dot)");
    return nullptr;
  }
  Tprns & c = *self->core;
  Buf bx, bw, bxd;
  double tol;
  if (
    !state_vector(args[0], c.n, bx) || !get_buf(args[1], bw, 3, false, "w_b")
    || !get_buf(args[2], bxd, 3, false, "x_dot") || !c.rank_tol(tol))
    return nullptr;
  try
  {
    c.mom->compute(bx.ptr());
  }
  catch (const std::exception & ex)
  {
    PyErr_SetString(PyExc_RuntimeError, ex.what());
    return nullptr;
  }
  return tprns_finish(c, c.step(bw.ptr(), bxd.ptr(), nullptr, nullptr, tol));
}

// step(w_b, x_dot, L0, x0_dot) -> result: the step at the quantities of the last compute
PyObject * Tprns_step(TprnsObject * self, PyObject * const * args, Py_ssize_t nargs)
{
  if (nargs != 4)
  {
    PyErr_SetString(PyExc_TypeError, "step(w_b, x_dot, L0, x0_dot)");
    return nullptr;
  }
  Tprns & c = *self->core;
  Buf bw, bxd, bl, b0;
  double tol;
  if (!get_buf(args[0], bw, 3, false, "w_b") || !get_buf(args[1], bxd, 3, false, "x_dot"))
    return nullptr;
  const double *L0 = nullptr, *x0 = nullptr;
  if (args[2] != Py_None)
  {
    if (!get_buf(args[2], bl, 3, false, "L0"))
      return nullptr;
    L0 = bl.ptr();
  }
  if (args[3] != Py_None)
  {
    if (!get_buf(args[3], b0, 3, false, "x0_dot"))
      return nullptr;
    x0 = b0.ptr();
  }
  if (!c.rank_tol(tol))
    return nullptr;
  return tprns_finish(c, c.step(bw.ptr(), bxd.ptr(), L0, x0, tol));
}
// ==== the central task's cycle (spacearm.runners.tasks.CentralTask.step) ====================
// Codes of Central.step / Joint.step / Loop.run beside the fault codes of runners.tasks:
// BAIL = this tick must run through the Python reference (nothing of it was kept).
constexpr int FAULT_NONFINITE = 1, FAULT_PLANNER = 3, FAULT_LIMIT = 6, BAIL = -1;
constexpr double RAD_TO_DEG = 180.0 / 3.14159265358979323846; // math.degrees: x * (180 / pi)

inline int tick_of(double x) { return static_cast<int>(x); }

struct Central
{
  Momentum * mom = nullptr; // ctrl.ws
  Engine * ct = nullptr;    // ComputedTorque's engine
  Tprns * planner = nullptr; // the fused planner, or:
  PyObject * plan_cb = nullptr; // Python: planner.step (+ limit avoidance) -> (singularity, engaged)
  Holder hold;
  int n = 0;
  long cycle_ticks = 1;
  double servo_dt = 0.0, control_dt = 0.0, limit_dt = 0.0, k_ee = 0.0, k_att = 0.0;
  bool check_limits = false, hold_limits = false, reactionless = false;
  // bus
  double *bx = nullptr, *bq_ref = nullptr, *bdq_ref = nullptr, *btau_ff = nullptr,
         *brow = nullptr, *bt_cycle = nullptr, *bcycle = nullptr, *bparams_seq = nullptr;
  // the task (CentralTask) and the controller (CentralController)
  double *sx = nullptr, *q_ref = nullptr, *dq_ref = nullptr, *ddq_ref = nullptr,
         *tau_ff = nullptr, *row = nullptr, *lo_tol = nullptr, *hi_tol = nullptr;
  double *head = nullptr, *dq = nullptr, *v_b = nullptr, *w_b = nullptr, *err = nullptr,
         *par = nullptr, *p0 = nullptr, *disp = nullptr, *rotvec = nullptr, *q0 = nullptr,
         *rate_limit = nullptr, *dq_plan = nullptr;
  double *R1 = nullptr, *R2 = nullptr, *svI = nullptr, *svJ = nullptr, *svJP = nullptr;
  double *lo = nullptr, *hi = nullptr, *rlo = nullptr, *rhi = nullptr;
  unsigned char * held = nullptr;
  double *kp = nullptr, *kd = nullptr;
  // scalars shared with Python (CentralTask.sync): cycle, ws_tick, params_seq, rate_scale,
  // ee_err_m, att_err_rad, rate_limit_engaged_cycles, limit_held_cycles, singularity, engaged
  double * sc = nullptr;
  // the central block's fields (offsets in the block)
  long o_head = 0, o_R1 = 0, o_R2 = 0, o_svI = 0, o_svJ = 0, o_svJP = 0, o_sing = 0,
       o_eng = 0, o_att = 0, o_ee = 0, head_len = 0, row_len = 0;
  std::vector<double> qsave, hsave;
  static const double zero3[3];

  enum { S_CYCLE, S_WS_TICK, S_SEQ, S_SCALE, S_EE_ERR, S_ATT_ERR, S_RATE, S_HELD, S_SING, S_ENG,
         S_N };

  bool beyond(const double * q) const
  {
    for (int i = 0; i < n; ++i) // np.any(q < lo_tol) or np.any(q > hi_tol)
      if (q[i] < lo_tol[i])
        return true;
    for (int i = 0; i < n; ++i)
      if (q[i] > hi_tol[i])
        return true;
    return false;
  }

  // the planner (steps "res = planner.step(ws, cmd_w, cmd_v)" and the limit avoidance);
  // 0, FAULT_PLANNER (LinAlgError / FloatingPointError), or -2 (another Python error, set)
  int plan(int & sing, int & eng)
  {
    if (planner)
    {
      double tol;
      if (!planner->rank_tol(tol))
        return -2;
      if (planner->step(head + 3, head, nullptr, nullptr, tol) < 0)
        return FAULT_PLANNER;
      if (!planner->publish())
        return -2;
      sing = planner->flags[0];
      eng = planner->flags[1];
      return 0;
    }
    PyObject * r = PyObject_CallNoArgs(plan_cb);
    if (!r)
    {
      static PyObject * fpe = nullptr;
      if (!fpe)
        fpe = PyExc_FloatingPointError;
      if (PyErr_ExceptionMatches(linalg_error()) || PyErr_ExceptionMatches(fpe))
      {
        PyErr_Clear();
        return FAULT_PLANNER;
      }
      return -2;
    }
    int s = 0, e = 0;
    const int ok = PyArg_ParseTuple(r, "ip", &s, &e);
    Py_DECREF(r);
    if (!ok)
      return -2;
    sing = s;
    eng = e;
    return 0;
  }

  // Step 5 of CentralController.step: CentralController._hold (record = True)
  void hold_step(const double * q)
  {
    const double dt = limit_dt;
    bool any = false;
    for (int i = 0; i < n; ++i)
    {
      double a = lo[i] - q[i];
      a /= dt;
      rlo[i] = a;
      double b = hi[i] - q[i];
      b /= dt;
      rhi[i] = b;
      const bool h = dq[i] < a || dq[i] > b;
      held[i] = h ? 1 : 0;
      any = any || h;
    }
    if (!any)
      return;
    for (int i = 0; i < n; ++i)
    { // np.clip(dq, np.minimum(rlo, 0), np.maximum(rhi, 0))
      const double lo_i = rlo[i] < 0.0 ? rlo[i] : 0.0, hi_i = rhi[i] > 0.0 ? rhi[i] : 0.0;
      double x = dq[i];
      if (x < lo_i)
        x = lo_i;
      if (x > hi_i)
        x = hi_i;
      dq[i] = x;
    }
    sa_base_velocity(n, mom->ISinv, mom->IM, mom->JTw, mom->Avw, mom->M, zero3, zero3, dq, v_b,
                     w_b);
    sc[S_HELD] += 1.0;
  }

  // CentralTask.step at `tick` -> fault code, BAIL, or -2 (a Python error is set)
  int step(long tick)
  {
    if (tick % cycle_ticks)
      return 0;
    if (*bparams_seq != sc[S_SEQ])
      return BAIL; // new tunables: the Python path applies them
    const double t = static_cast<double>(tick) * servo_dt;
    const int xs = mom->xsize();
    std::memcpy(sx, bx, sizeof(double) * xs);
    const bool first = sc[S_CYCLE] <= 0.0;
    std::memcpy(qsave.data(), q_ref, sizeof(double) * n);
    if (!first)
      for (int i = 0; i < n; ++i)
      { // q_ref += dq_ref dt (np.multiply into tmp, then +=)
        const double a = dq_ref[i] * control_dt;
        q_ref[i] += a;
      }
    if (check_limits && (beyond(sx + 7) || beyond(q_ref)))
    {
      std::memcpy(bq_ref, q_ref, sizeof(double) * n);
      return FAULT_LIMIT;
    }
    // CentralController.step: ws.compute, steps 1-2 (sa_central_refs), the planner, 3-4
    // (sa_central_post), 5 (hold)
    mom->compute(sx);
    par[4] = k_ee;
    par[5] = k_att;
    std::memcpy(hsave.data(), head, sizeof(double) * head_len);
    if (sa_central_refs(t, par, p0, disp, rotvec, q0, mom->pe, mom->x + 3, head, err) != 0)
    { // the Python path takes it (nothing kept)
      std::memcpy(q_ref, qsave.data(), sizeof(double) * n);
      std::memcpy(head, hsave.data(), sizeof(double) * head_len);
      return BAIL;
    }
    sc[S_EE_ERR] = err[0];
    sc[S_ATT_ERR] = err[1];
    int sing = 0, eng = 0;
    const int pr = plan(sing, eng);
    if (pr)
      return pr;
    sc[S_SING] = sing;
    sc[S_ENG] = eng;
    const double scale = sa_central_post(n, dq_plan, rate_limit, dq, mom->ISinv, mom->IM,
                                         mom->JTw, mom->Avw, mom->M, zero3, zero3, v_b, w_b,
                                         head); // zero momentum: bind_central's condition
    sc[S_SCALE] = scale;
    if (scale < 1.0)
      sc[S_RATE] += 1.0;
    if (reactionless)
      head[3] = head[4] = head[5] = 0.0;
    if (hold_limits)
      hold_step(q_ref);
    // back in CentralTask.step
    sc[S_WS_TICK] = static_cast<double>(tick);
    if (!first)
      for (int i = 0; i < n; ++i)
      { // ddq_ref = (dq - dq_ref) / dt
        double a = dq[i] - dq_ref[i];
        a /= control_dt;
        ddq_ref[i] = a;
      }
    std::memcpy(dq_ref, dq, sizeof(double) * n);
    ct->computed_torque(sx, q_ref, dq_ref, ddq_ref, kp, kd, tau_ff);
    bool ok = true;
    for (int i = 0; i < n; ++i)
      if (!std::isfinite(tau_ff[i]))
        ok = false;
    std::memcpy(bq_ref, q_ref, sizeof(double) * n);
    std::memcpy(bdq_ref, dq_ref, sizeof(double) * n);
    std::memcpy(btau_ff, tau_ff, sizeof(double) * n);
    // the central block of a log row (CentralTask._fill_row, CentralController.write_result)
    std::memcpy(row + o_head, head, sizeof(double) * head_len);
    std::memcpy(row + o_R1, R1, sizeof(double) * 3);
    std::memcpy(row + o_R2, R2, sizeof(double) * 3);
    std::memcpy(row + o_svI, svI, sizeof(double) * 3);
    std::memcpy(row + o_svJ, svJ, sizeof(double) * 3);
    std::memcpy(row + o_svJP, svJP, sizeof(double) * 3);
    row[o_sing] = static_cast<double>(sing);
    row[o_eng] = eng ? 1.0 : 0.0;
    row[o_att] = err[1] * RAD_TO_DEG;
    row[o_ee] = err[0] * 1e3;
    std::memcpy(brow, row, sizeof(double) * row_len);
    *bt_cycle = t;
    sc[S_CYCLE] += 1.0;
    *bcycle = sc[S_CYCLE];
    return ok ? 0 : FAULT_NONFINITE;
  }
};
const double Central::zero3[3] = {0.0, 0.0, 0.0};

typedef struct
{
  PyObject_HEAD Central * core;
} CentralObject;

PyTypeObject CentralType = {PyVarObject_HEAD_INIT(nullptr, 0)};

// Central(momentum, ct_engine, planner: Tprns | None, plan_cb | None, arrays, settings)
PyObject * Central_new(PyTypeObject * type, PyObject * args, PyObject *)
{
  PyObject *momo, *cto, *plo, *cb, *arrays, *cfg;
  if (!PyArg_ParseTuple(args, "O!O!OOO!O!", &MomentumType, &momo, &EngineType, &cto, &plo, &cb,
                        &PyDict_Type, &arrays, &PyDict_Type, &cfg))
    return nullptr;
  if ((plo == Py_None) == (cb == Py_None) || (plo != Py_None && !PyObject_TypeCheck(plo, &TprnsType))
      || (cb != Py_None && !PyCallable_Check(cb)))
  {
    PyErr_SetString(PyExc_TypeError, "give either a Tprns planner or a plan callback");
    return nullptr;
  }
  CentralObject * self = reinterpret_cast<CentralObject *>(type->tp_alloc(type, 0));
  if (!self)
    return nullptr;
  Central * c = self->core = new Central();
  Holder & h = c->hold;
  c->mom = reinterpret_cast<MomentumObject *>(h.keep(momo))->core;
  c->ct = reinterpret_cast<EngineObject *>(h.keep(cto))->eng;
  if (plo != Py_None)
    c->planner = reinterpret_cast<TprnsObject *>(h.keep(plo))->core;
  else
    c->plan_cb = h.keep(cb);
  const int n = c->n = c->mom->n;
  double fcheck = 0, fhold = 0, freact = 0;
  long row_len = 0, head_len = 0;
  if (c->ct->n != n)
  {
    Py_DECREF(self);
    PyErr_SetString(PyExc_ValueError, "the computed-torque engine has another number of joints");
    return nullptr;
  }
  bool ok = dict_int(cfg, "cycle_ticks", c->cycle_ticks)
            && dict_num(cfg, "servo_dt", c->servo_dt) && dict_num(cfg, "control_dt", c->control_dt)
            && dict_num(cfg, "limit_dt", c->limit_dt) && dict_num(cfg, "k_ee", c->k_ee)
            && dict_num(cfg, "k_att", c->k_att) && dict_num(cfg, "check_limits", fcheck)
            && dict_num(cfg, "hold_limits", fhold) && dict_num(cfg, "reactionless", freact)
            && dict_int(cfg, "row_len", row_len) && dict_int(cfg, "head_len", head_len)
            && dict_int(cfg, "o_head", c->o_head) && dict_int(cfg, "o_R1", c->o_R1)
            && dict_int(cfg, "o_R2", c->o_R2) && dict_int(cfg, "o_svI", c->o_svI)
            && dict_int(cfg, "o_svJ", c->o_svJ) && dict_int(cfg, "o_svJP", c->o_svJP)
            && dict_int(cfg, "o_sing", c->o_sing) && dict_int(cfg, "o_eng", c->o_eng)
            && dict_int(cfg, "o_att", c->o_att) && dict_int(cfg, "o_ee", c->o_ee);
  if (ok && (c->cycle_ticks < 1 || head_len != 14 || row_len < c->o_head + head_len))
  {
    PyErr_SetString(PyExc_ValueError, "bad central layout");
    ok = false;
  }
  c->check_limits = fcheck != 0.0;
  c->hold_limits = fhold != 0.0;
  c->reactionless = freact != 0.0;
  c->row_len = row_len;
  c->head_len = head_len;
  const int xs = 13 + 2 * n;
  ok = ok && (c->bx = h.d(arrays, "bus_x", xs, false))
       && (c->bq_ref = h.d(arrays, "bus_q_ref", n, true))
       && (c->bdq_ref = h.d(arrays, "bus_dq_ref", n, true))
       && (c->btau_ff = h.d(arrays, "bus_tau_ff", n, true))
       && (c->brow = h.d(arrays, "bus_central_row", row_len, true))
       && (c->bt_cycle = h.d(arrays, "bus_t_cycle", 1, true))
       && (c->bcycle = h.d(arrays, "bus_cycle", 1, true))
       && (c->bparams_seq = h.d(arrays, "bus_params_seq", 1, false))
       && (c->sx = h.d(arrays, "state_x", xs, true)) && (c->q_ref = h.d(arrays, "q_ref", n, true))
       && (c->dq_ref = h.d(arrays, "dq_ref", n, true))
       && (c->ddq_ref = h.d(arrays, "ddq_ref", n, true))
       && (c->tau_ff = h.d(arrays, "tau_ff", n, true)) && (c->row = h.d(arrays, "row", row_len, true))
       && (c->lo_tol = h.d(arrays, "lo_tol", n, false)) && (c->hi_tol = h.d(arrays, "hi_tol", n, false))
       && (c->head = h.d(arrays, "head", head_len, true)) && (c->dq = h.d(arrays, "dq", n, true))
       && (c->v_b = h.d(arrays, "v_b", 3, true)) && (c->w_b = h.d(arrays, "w_b", 3, true))
       && (c->err = h.d(arrays, "err", 2, true)) && (c->par = h.d(arrays, "par", 8, true))
       && (c->p0 = h.d(arrays, "p0", 3, false)) && (c->disp = h.d(arrays, "displacement", 3, false))
       && (c->rotvec = h.d(arrays, "rotvec", 3, false)) && (c->q0 = h.d(arrays, "q0", 4, false))
       && (c->dq_plan = h.d(arrays, "dq_plan", n, true)) && (c->R1 = h.d(arrays, "R1", 3, false))
       && (c->R2 = h.d(arrays, "R2", 3, false)) && (c->svI = h.d(arrays, "sv_I_M", 3, false))
       && (c->svJ = h.d(arrays, "sv_J_M", 3, false))
       && (c->svJP = h.d(arrays, "sv_J_M_P", 3, false)) && (c->lo = h.d(arrays, "lo", n, false))
       && (c->hi = h.d(arrays, "hi", n, false)) && (c->rlo = h.d(arrays, "rlo", n, true))
       && (c->rhi = h.d(arrays, "rhi", n, true))
       && (c->held = static_cast<unsigned char *>(h.item(arrays, "limit_held", n, true, '?')))
       && (c->kp = h.d(arrays, "kp", n, false)) && (c->kd = h.d(arrays, "kd", n, false))
       && (c->sc = h.d(arrays, "scalars", Central::S_N, true));
  if (ok)
  {
    c->rate_limit = static_cast<double *>(h.item(arrays, "rate_limit", n, false, 'd', true));
    ok = !PyErr_Occurred();
  }
  if (ok && c->planner && (c->planner->n != n || c->planner->dq != c->dq_plan
                           || c->planner->mom != c->mom))
  {
    PyErr_SetString(PyExc_ValueError, "the planner is bound to other arrays");
    ok = false;
  }
  if (!ok)
  {
    Py_DECREF(self);
    return nullptr;
  }
  c->qsave.assign(n, 0.0);
  c->hsave.assign(head_len, 0.0);
  return reinterpret_cast<PyObject *>(self);
}

PyObject * code_result(int code)
{
  if (code == -2)
    return nullptr; // a Python error is set
  return PyLong_FromLong(code);
}

// step(tick) -> fault code (0 none) or -1 (BAIL: run this tick through CentralTask.step)
PyObject * Central_step(CentralObject * self, PyObject * const * args, Py_ssize_t nargs)
{
  long tick;
  if (nargs != 1 || !get_nsteps(args[0], tick))
  {
    if (!PyErr_Occurred())
      PyErr_SetString(PyExc_TypeError, "step(tick)");
    return nullptr;
  }
  try
  {
    return code_result(self->core->step(tick));
  }
  catch (const std::exception & ex)
  {
    PyErr_SetString(PyExc_RuntimeError, ex.what());
    return nullptr;
  }
}

// ==== the joint task's tick (spacearm.runners.tasks.JointTask.step) =========================
struct Joint
{
  Holder hold;
  int n = 0;
  long cycle_ticks = 1, ring_rows = 0, width = 0;
  double servo_dt = 0.0, alpha = 0.0, M = 0.0;
  bool every = false, defer = false;
  Momentum * mom = nullptr;        // JointTask.ws
  Central * shared = nullptr;      // offline: the central task whose ws the planning rows reuse
  double *bx = nullptr, *bq_ref = nullptr, *bdq_ref = nullptr, *btau_ff = nullptr,
         *bt_cycle = nullptr, *btau = nullptr, *bjoint_tick = nullptr, *bcentral = nullptr,
         *ring = nullptr, *ring_head = nullptr, *bparams_seq = nullptr;
  double *sx = nullptr, *q_cmd = nullptr, *row = nullptr, *tau = nullptr, *kp = nullptr,
         *kd = nullptr, *limit = nullptr, *sc = nullptr; // sc: [params_seq]
  const long long * take = nullptr;
  long o_central = 0, central_len = 0, o_ee = 0, o_mom = 0, o_q_ref = 0, o_dq_ref = 0,
       o_tau = 0, o_state = 0;
  std::vector<double> ysave;

  // JointTask.step -> 0, FAULT_NONFINITE never (a suspicious torque bails), or BAIL
  int step(long tick)
  {
    if (*bparams_seq != sc[0])
      return BAIL;
    const int xs = 13 + 2 * n;
    std::memcpy(sx, bx, sizeof(double) * xs);
    const double t = static_cast<double>(tick) * servo_dt;
    std::memcpy(ysave.data(), tau, sizeof(double) * n);
    servo_command(n, q_cmd, bq_ref, bdq_ref, t, *bt_cycle);
    servo_core(n, tau, sx + 7, sx + 13 + n, q_cmd, bdq_ref, btau_ff, kp, kd, limit, alpha);
    if (vec_suspicious(n, tau))
    { // tau @ tau might not be finite: the Python path decides (nothing kept)
      std::memcpy(tau, ysave.data(), sizeof(double) * n);
      return BAIL;
    }
    std::memcpy(btau, tau, sizeof(double) * n);
    *bjoint_tick = static_cast<double>(tick);
    if (every || tick % cycle_ticks == 0)
      push_row(t, tick);
    return 0;
  }

  // JointTask.assemble_row + Bus.push_row
  void push_row(double t, long tick)
  {
    double * r = row;
    r[0] = t;
    for (int i = 0; i < 13 + 2 * n; ++i)
      r[o_state + i] = sx[take[i]];
    std::memcpy(r + o_central, bcentral, sizeof(double) * central_len);
    if (!defer)
    {
      const Momentum * m = mom;
      if (shared && shared->sc[Central::S_WS_TICK] == static_cast<double>(tick))
        m = shared->mom; // computed at this very state by this tick's plan
      else
        mom->compute(sx);
      std::memcpy(r + o_ee, m->pe, sizeof(double) * 3);
      sa_momentum_PL(n, m->M, m->Avw, m->JTw, m->IS, m->IM, sx + 7 + n, sx + 10 + n,
                     sx + 13 + n, r + o_mom, r + o_mom + 3);
    }
    std::memcpy(r + o_q_ref, q_cmd, sizeof(double) * n);
    std::memcpy(r + o_dq_ref, bdq_ref, sizeof(double) * n);
    std::memcpy(r + o_tau, btau, sizeof(double) * n);
    const long head = static_cast<long>(*ring_head);
    std::memcpy(ring + (head % ring_rows) * width, r, sizeof(double) * width);
    *ring_head = static_cast<double>(head + 1);
  }
};

typedef struct
{
  PyObject_HEAD Joint * core;
} JointObject;

PyTypeObject JointType = {PyVarObject_HEAD_INIT(nullptr, 0)};

// Joint(momentum | None, shared: Central | None, arrays, settings)
PyObject * Joint_new(PyTypeObject * type, PyObject * args, PyObject *)
{
  PyObject *momo, *sho, *arrays, *cfg;
  if (!PyArg_ParseTuple(args, "OOO!O!", &momo, &sho, &PyDict_Type, &arrays, &PyDict_Type, &cfg))
    return nullptr;
  if ((momo != Py_None && !PyObject_TypeCheck(momo, &MomentumType))
      || (sho != Py_None && !PyObject_TypeCheck(sho, &CentralType)))
  {
    PyErr_SetString(PyExc_TypeError, "Joint(momentum | None, shared | None, arrays, settings)");
    return nullptr;
  }
  JointObject * self = reinterpret_cast<JointObject *>(type->tp_alloc(type, 0));
  if (!self)
    return nullptr;
  Joint * c = self->core = new Joint();
  Holder & h = c->hold;
  long n = 0, every = 0, defer = 0;
  bool ok = dict_int(cfg, "n", n) && dict_int(cfg, "cycle_ticks", c->cycle_ticks)
            && dict_int(cfg, "ring_rows", c->ring_rows) && dict_int(cfg, "width", c->width)
            && dict_num(cfg, "servo_dt", c->servo_dt) && dict_num(cfg, "alpha", c->alpha)
            && dict_int(cfg, "log_every_step", every) && dict_int(cfg, "defer_log", defer)
            && dict_int(cfg, "o_central", c->o_central)
            && dict_int(cfg, "central_len", c->central_len) && dict_int(cfg, "o_ee", c->o_ee)
            && dict_int(cfg, "o_mom", c->o_mom) && dict_int(cfg, "o_q_ref", c->o_q_ref)
            && dict_int(cfg, "o_dq_ref", c->o_dq_ref) && dict_int(cfg, "o_tau", c->o_tau)
            && dict_int(cfg, "o_state", c->o_state);
  c->n = static_cast<int>(n);
  c->every = every != 0;
  c->defer = defer != 0;
  if (ok && (n < 1 || c->cycle_ticks < 1 || c->ring_rows < 1 || (!c->defer && momo == Py_None)))
  {
    PyErr_SetString(PyExc_ValueError, "bad joint settings");
    ok = false;
  }
  if (ok && momo != Py_None)
  {
    c->mom = reinterpret_cast<MomentumObject *>(h.keep(momo))->core;
    c->M = c->mom->M;
    ok = c->mom->n == n;
    if (!ok)
      PyErr_SetString(PyExc_ValueError, "the workspace has another number of joints");
  }
  if (ok && sho != Py_None)
    c->shared = reinterpret_cast<CentralObject *>(h.keep(sho))->core;
  const int xs = 13 + 2 * c->n;
  ok = ok && (c->bx = h.d(arrays, "bus_x", xs, false))
       && (c->bq_ref = h.d(arrays, "bus_q_ref", n, false))
       && (c->bdq_ref = h.d(arrays, "bus_dq_ref", n, false))
       && (c->btau_ff = h.d(arrays, "bus_tau_ff", n, false))
       && (c->bt_cycle = h.d(arrays, "bus_t_cycle", 1, false))
       && (c->btau = h.d(arrays, "bus_tau", n, true))
       && (c->bjoint_tick = h.d(arrays, "bus_joint_tick", 1, true))
       && (c->bcentral = h.d(arrays, "bus_central_row", c->central_len, false))
       && (c->ring = h.d(arrays, "bus_ring", c->ring_rows * c->width, true))
       && (c->ring_head = h.d(arrays, "bus_ring_head", 2, true))
       && (c->bparams_seq = h.d(arrays, "bus_params_seq", 1, false))
       && (c->sx = h.d(arrays, "state_x", xs, true)) && (c->q_cmd = h.d(arrays, "q_cmd", n, true))
       && (c->row = h.d(arrays, "row", c->width, true)) && (c->tau = h.d(arrays, "tau", n, true))
       && (c->kp = h.d(arrays, "kp", n, false)) && (c->kd = h.d(arrays, "kd", n, false))
       && (c->limit = h.d(arrays, "limit", n, false)) && (c->sc = h.d(arrays, "scalars", 1, true))
       && (c->take = static_cast<const long long *>(h.item(arrays, "take", xs, false, 'q')));
  if (ok)
  {
    const long last[] = {c->o_central + c->central_len, c->o_ee + 3, c->o_mom + 6,
                         c->o_q_ref + n, c->o_dq_ref + n, c->o_tau + n, c->o_state + xs};
    for (long e : last)
      ok = ok && e <= c->width;
    for (int i = 0; ok && i < xs; ++i)
      ok = c->take[i] >= 0 && c->take[i] < xs;
    if (!ok)
      PyErr_SetString(PyExc_ValueError, "bad row layout");
  }
  if (!ok)
  {
    Py_DECREF(self);
    return nullptr;
  }
  c->ysave.assign(c->n, 0.0);
  return reinterpret_cast<PyObject *>(self);
}

// step(tick) -> 0 or -1 (BAIL: run this tick through JointTask.step)
PyObject * Joint_step(JointObject * self, PyObject * const * args, Py_ssize_t nargs)
{
  long tick;
  if (nargs != 1 || !get_nsteps(args[0], tick))
  {
    if (!PyErr_Occurred())
      PyErr_SetString(PyExc_TypeError, "step(tick)");
    return nullptr;
  }
  try
  {
    return code_result(self->core->step(tick));
  }
  catch (const std::exception & ex)
  {
    PyErr_SetString(PyExc_RuntimeError, ex.what());
    return nullptr;
  }
}

// ==== the offline loop (spacearm.runners.dynamic.TaskSet.tick, tick after tick) =============
struct Loop
{
  Holder hold;
  Engine * dyn = nullptr;
  Central * central = nullptr;
  Joint * joint = nullptr;
  int n = 0;
  long substeps = 1;
  double dt = 0.0, servo_dt = 0.0, max_rate2 = 0.0, max_rate = 0.0;
  double *q = nullptr, *v = nullptr, *btau = nullptr, *bx = nullptr, *bdyn_t = nullptr,
         *bdyn_tick = nullptr, *ring_head = nullptr, *sc = nullptr; // sc: [t, tick]
  const double * fb = nullptr;

  // DynamicsTask.step: substeps CF4 steps holding bus.tau, then _publish -> fault code
  int dynamics()
  {
    Engine & E = *dyn;
    E.tf.tail(n) = Eigen::Map<const VectorXd>(btau, n);
    double t = sc[0];
    for (long j = 0; j < substeps; ++j)
    {
      E.cf4(dt, fb);
      E.q0.swap(E.qout);
      t += dt;
    }
    sc[0] = t;
    sc[1] += 1.0;
    const int f = E.state_x(bx, max_rate2, max_rate);
    *bdyn_t = sc[1] * servo_dt;
    *bdyn_tick = sc[1];
    return f;
  }
};

typedef struct
{
  PyObject_HEAD Loop * core;
} LoopObject;

PyTypeObject LoopType = {PyVarObject_HEAD_INIT(nullptr, 0)};

// Loop(engine, central, joint, arrays, settings)
PyObject * Loop_new(PyTypeObject * type, PyObject * args, PyObject *)
{
  PyObject *eo, *co, *jo, *arrays, *cfg;
  if (!PyArg_ParseTuple(args, "O!O!O!O!O!", &EngineType, &eo, &CentralType, &co, &JointType, &jo,
                        &PyDict_Type, &arrays, &PyDict_Type, &cfg))
    return nullptr;
  LoopObject * self = reinterpret_cast<LoopObject *>(type->tp_alloc(type, 0));
  if (!self)
    return nullptr;
  Loop * c = self->core = new Loop();
  Holder & h = c->hold;
  c->dyn = reinterpret_cast<EngineObject *>(h.keep(eo))->eng;
  c->central = reinterpret_cast<CentralObject *>(h.keep(co))->core;
  c->joint = reinterpret_cast<JointObject *>(h.keep(jo))->core;
  const int n = c->n = c->dyn->n;
  bool ok = c->central->n == n && c->joint->n == n
            && dict_int(cfg, "substeps", c->substeps) && dict_num(cfg, "dt", c->dt)
            && dict_num(cfg, "servo_dt", c->servo_dt) && dict_num(cfg, "max_rate2", c->max_rate2)
            && dict_num(cfg, "max_rate", c->max_rate);
  if (ok && (c->substeps < 1 || !(c->dt > 0.0)))
  {
    PyErr_SetString(PyExc_ValueError, "bad loop settings");
    ok = false;
  }
  ok = ok && (c->q = h.d(arrays, "q", n + 7, true)) && (c->v = h.d(arrays, "v", n + 6, true))
       && (c->btau = h.d(arrays, "bus_tau", n, false))
       && (c->bx = h.d(arrays, "bus_x", 13 + 2 * n, true))
       && (c->bdyn_t = h.d(arrays, "bus_dyn_t", 1, true))
       && (c->bdyn_tick = h.d(arrays, "bus_dyn_tick", 1, true))
       && (c->ring_head = h.d(arrays, "bus_ring_head", 2, false))
       && (c->sc = h.d(arrays, "scalars", 2, true));
  if (ok)
  {
    c->fb = static_cast<const double *>(h.item(arrays, "fb", 6, false, 'd', true));
    ok = !PyErr_Occurred();
  }
  if (!ok)
  {
    if (!PyErr_Occurred())
      PyErr_SetString(PyExc_ValueError, "the tasks have other numbers of joints");
    Py_DECREF(self);
    return nullptr;
  }
  return reinterpret_cast<PyObject *>(self);
}

// run(k, last, rows) -> (tick, task, code): from the completed tick k, ticks k+1 .. last in
// the paper's order (dynamics, central, joint) until `rows` log rows were pushed, a fault
// (code > 0), or a bail (code -1: `task` 1 = central, 2 = joint; the dynamics of `tick` ran,
// and for 2 its central step too). task 0 = dynamics (code > 0) or none (code 0).
PyObject * Loop_run(LoopObject * self, PyObject * const * args, Py_ssize_t nargs)
{
  long k, last, rows;
  if (nargs != 3 || !get_nsteps(args[0], k) || !get_nsteps(args[1], last)
      || !get_nsteps(args[2], rows))
  {
    if (!PyErr_Occurred())
      PyErr_SetString(PyExc_TypeError, "run(k, last, rows)");
    return nullptr;
  }
  Loop & L = *self->core;
  Engine & E = *L.dyn;
  int task = 0, code = 0;
  const double stop_at = *L.ring_head + static_cast<double>(rows);
  try
  {
    E.q0 = Eigen::Map<const VectorXd>(L.q, E.nq);
    E.v0 = Eigen::Map<const VectorXd>(L.v, E.nv);
    while (k < last)
    {
      ++k;
      code = L.dynamics();
      if (code)
        break;
      code = L.central->step(k);
      if (code)
      {
        task = 1;
        break;
      }
      code = L.joint->step(k);
      if (code)
      {
        task = 2;
        break;
      }
      if (*L.ring_head >= stop_at)
        break;
    }
    Eigen::Map<VectorXd>(L.q, E.nq) = E.q0;
    Eigen::Map<VectorXd>(L.v, E.nv) = E.v0;
  }
  catch (const std::exception & ex)
  {
    PyErr_SetString(PyExc_RuntimeError, ex.what());
    return nullptr;
  }
  if (code == -2)
    return nullptr;
  return Py_BuildValue("lii", k, task, code);
}
// ==== the zero-momentum path (spacearm.planners.optimal.zero_momentum) ======================
// ZeroMomentumPath's integration of a joint path at zero momentum with its exact sensitivities
// (the 4th-order Magnus method on the Gauss points; see that module's docstring), and the
// global planner's task matrices G at the points of a path with their central differences
// (OptimalProblem.scaled_G). The same formulas in the same order as the Python references
// (evaluate_reference, scaled_G): Pinocchio's C++ computeCentroidalMap where those call its
// Python binding, Eigen's LU where they call numpy.linalg.solve, and the momentum's joint
// derivative in two passes (centroidal_dq) where they call computeCentroidalDynamicsDerivatives
// (which runs the whole RNEA derivatives: 4x the time): equal to rounding
// (tests/parity/test_fast_zero_momentum.py).
struct ZeroMomentum
{
  Momentum * mom = nullptr; // the model, and the workspace that task_matrices fills
  pinocchio::Data data;
  VectorXd qpin, v;
  std::vector<Eigen::Matrix<double, 3, Eigen::Dynamic>> Sq, Sdq;
  std::vector<Eigen::Matrix3d> Rg;
  // centroidal_dq's: world spatial velocities, subtree momenta and inertias per joint
  std::vector<pinocchio::Motion> V;
  std::vector<pinocchio::Force> hs;
  std::vector<pinocchio::Inertia> Ys;
  Eigen::Matrix<double, 3, Eigen::Dynamic> dL;
  std::vector<double> x; // a State vector: the base at the identity, the joints set per point
  Holder hold;
};

typedef struct
{
  PyObject_HEAD ZeroMomentum * core;
} ZeroMomentumObject;

PyTypeObject ZeroMomentumType = {PyVarObject_HEAD_INIT(nullptr, 0)};

typedef Eigen::Matrix<double, 3, 3, Eigen::RowMajor> Mat3R;

// so3_exp of zero_momentum.py: I + (sin t / t) K + ((1 - cos t) / t^2) K^2 (t^2 < 1e-16: the
// series I + K + K^2 / 2)
inline Eigen::Matrix3d so3_exp(const Eigen::Vector3d & w)
{
  const double th2 = w.dot(w);
  Eigen::Matrix3d K;
  K << 0.0, -w[2], w[1], w[2], 0.0, -w[0], -w[1], w[0], 0.0;
  const Eigen::Matrix3d KK = K * K;
  if (th2 < 1e-16)
    return Eigen::Matrix3d::Identity() + K + 0.5 * KK;
  const double th = std::sqrt(th2);
  return Eigen::Matrix3d::Identity() + (std::sin(th) / th) * K + ((1.0 - std::cos(th)) / th2) * KK;
}

// d L_c / d q (3 x n: the angular rows of the centroidal momentum h_g = A_g(q) v, world axes
// about the system CoM, per joint angle at fixed v) into z.dL, from the data of a
// computeCentroidalMap at q (world placements oMi and world joint axes J) and v (6 + n; the
// free flyer first, the base at the identity so that its local and world axes coincide).
// What computeCentroidalDynamicsDerivatives' dh_dq[3:6, 6:] is (tests/parity compare them),
// in one forward and one backward pass instead of the RNEA derivatives:
//   with V_i the world spatial velocity of body i, Y_i its world spatial inertia and, for the
//   subtree of joint j, h_j = sum Y_i V_i and Y_j = sum Y_i: d S_k / d q_j = S_j x S_k for
//   every axis S_k below j, so d V_i / d q_j = S_j x (V_i - V_parent(j)) and
//   d h_o / d q_j = S_j x* h_j - Y_j (S_j x V_parent(j)) (the momentum about the world
//   origin); L_c = L_o - c x P gives d L_c / d q_j = dL_o - (dc_j x P) - (c x dP), with the
//   CoM's motion dc_j = (m_j / M) (v_j + w_j x c_j) (m_j, c_j the subtree's mass and CoM).
inline void centroidal_dq(ZeroMomentum & z, const VectorXd & v)
{
  const pinocchio::Model & model = z.mom->model;
  const pinocchio::Data & d = z.data;
  const int nj = model.njoints;
  z.V[0].setZero();
  for (int i = 1; i < nj; ++i)
  {
    const int iv = model.idx_vs[i];
    pinocchio::Motion Vi = z.V[static_cast<size_t>(model.parents[i])];
    for (int k = 0; k < model.nvs[i]; ++k)
      Vi += pinocchio::Motion(d.J.col(iv + k) * v[iv + k]);
    z.V[i] = Vi;
    z.Ys[i] = d.oMi[i].act(model.inertias[i]);
    z.hs[i] = z.Ys[i] * Vi;
  }
  for (int i = nj - 1; i >= 2; --i)
  {
    const size_t p = static_cast<size_t>(model.parents[i]);
    z.hs[p] += z.hs[i];
    z.Ys[p] += z.Ys[i];
  }
  const double M = z.Ys[1].mass();
  const Eigen::Vector3d c = z.Ys[1].lever();
  const Eigen::Vector3d P = z.hs[1].linear();
  for (int i = 2; i < nj; ++i)
  {
    const int iv = model.idx_vs[i];
    const pinocchio::Motion S(d.J.col(iv));
    const pinocchio::Force dh =
      S.cross(z.hs[i]) - z.Ys[i] * S.cross(z.V[static_cast<size_t>(model.parents[i])]);
    const Eigen::Vector3d dc =
      (z.Ys[i].mass() / M) * (S.linear() + S.angular().cross(z.Ys[i].lever()));
    z.dL.col(iv - 6) = dh.angular() - dc.cross(P) - c.cross(dh.linear());
  }
}

// ZeroMomentum(momentum): over the model of a Momentum (the same URDF and inertias)
PyObject * ZeroMomentum_new(PyTypeObject * type, PyObject * args, PyObject *)
{
  PyObject * momo;
  if (!PyArg_ParseTuple(args, "O!", &MomentumType, &momo))
    return nullptr;
  ZeroMomentumObject * self = reinterpret_cast<ZeroMomentumObject *>(type->tp_alloc(type, 0));
  if (!self)
    return nullptr;
  ZeroMomentum * z = nullptr;
  try
  {
    z = self->core = new ZeroMomentum();
    z->mom = reinterpret_cast<MomentumObject *>(z->hold.keep(momo))->core;
    const pinocchio::Model & model = z->mom->model;
    z->data = pinocchio::Data(model);
    z->qpin = pinocchio::neutral(model);
    z->v.setZero(model.nv);
    z->V.assign(static_cast<size_t>(model.njoints), pinocchio::Motion::Zero());
    z->hs.assign(static_cast<size_t>(model.njoints), pinocchio::Force::Zero());
    z->Ys.assign(static_cast<size_t>(model.njoints), pinocchio::Inertia::Zero());
    z->dL.setZero(3, model.nv - 6);
    z->x.assign(static_cast<size_t>(z->mom->xsize()), 0.0);
    z->x[3] = 1.0; // the base quaternion w
  }
  catch (const std::exception & ex)
  {
    Py_DECREF(self);
    PyErr_SetString(PyExc_RuntimeError, ex.what());
    return nullptr;
  }
  return reinterpret_cast<PyObject *>(self);
}

// integrate(N, m, h, qg, dqg, B0g, B1g, R0, R, W, dphi, dW): the attitude along the path whose
// joint angles and rates at the 2N Gauss points are qg, dqg (2N x n; rad, rad/s), from R0
// (world from base) with intervals of h (s): R (N+1 x 3 x 3) at the interval ends, W (2N x 3)
// the base rate at the Gauss points (base frame, rad/s); with dphi (N+1 x 3 x m n) the attitude
// Jacobians per path coefficient, the basis values B0g (2N x m) and their time derivatives B1g;
// with dW (2N x 3 x m n, needs dphi) the base rate's Jacobians. dphi, dW may be None.
PyObject * ZeroMomentum_integrate(ZeroMomentumObject * self, PyObject * const * args, Py_ssize_t nargs)
{
  if (nargs != 12)
  {
    PyErr_SetString(PyExc_TypeError, "integrate(N, m, h, qg, dqg, B0g, B1g, R0, R, W, dphi, dW)");
    return nullptr;
  }
  ZeroMomentum & z = *self->core;
  const int n = z.mom->n;
  long N = 0, m = 0;
  double h = 0.0;
  if (!get_nsteps(args[0], N) || !get_nsteps(args[1], m) || !get_double(args[2], h, "h"))
    return nullptr;
  if (N < 1 || m < 1 || !(h > 0.0))
  {
    PyErr_SetString(PyExc_ValueError, "N >= 1, m >= 1 and h > 0");
    return nullptr;
  }
  const bool derivs = args[10] != Py_None, rates = args[11] != Py_None;
  if (rates && !derivs)
  {
    PyErr_SetString(PyExc_ValueError, "dW needs dphi");
    return nullptr;
  }
  const Py_ssize_t G2 = 2 * N, mn = m * n;
  Buf bq, bdq, bB0, bB1, bR0, bR, bW, bphi, bdW;
  if (
    !get_buf(args[3], bq, G2 * n, false, "qg") || !get_buf(args[4], bdq, G2 * n, false, "dqg")
    || !get_buf(args[5], bB0, G2 * m, false, "B0g") || !get_buf(args[6], bB1, G2 * m, false, "B1g")
    || !get_buf(args[7], bR0, 9, false, "R0") || !get_buf(args[8], bR, (N + 1) * 9, true, "R")
    || !get_buf(args[9], bW, G2 * 3, true, "W")
    || (derivs && !get_buf(args[10], bphi, (N + 1) * 3 * mn, true, "dphi"))
    || (rates && !get_buf(args[11], bdW, G2 * 3 * mn, true, "dW")))
    return nullptr;
  const pinocchio::Model & model = z.mom->model;
  pinocchio::Data & d = z.data;
  const double *qg = bq.ptr(), *dqg = bdq.ptr(), *B0 = bB0.ptr(), *B1 = bB1.ptr();
  double * W = bW.ptr();
  z.Sdq.resize(static_cast<size_t>(G2));
  z.Rg.resize(static_cast<size_t>(G2));
  if (derivs)
    z.Sq.resize(static_cast<size_t>(G2));
  try
  {
    for (Py_ssize_t g = 0; g < G2; ++g)
    {
      for (int j = 0; j < n; ++j)
        z.qpin[7 + j] = qg[g * n + j];
      pinocchio::computeCentroidalMap(model, d, z.qpin);
      const Eigen::Matrix3d IS = d.Ag.block<3, 3>(3, 3);
      const Eigen::PartialPivLU<Eigen::Matrix3d> lu(IS);
      z.Sdq[g] = -lu.solve(d.Ag.block(3, 6, 3, n));
      const Eigen::Map<const VectorXd> dq(dqg + g * n, n);
      const Eigen::Vector3d w = z.Sdq[g] * dq;
      for (int i = 0; i < 3; ++i)
        W[g * 3 + i] = w[i];
      if (derivs)
      {
        z.v.segment<3>(3) = w;
        z.v.tail(n) = dq;
        centroidal_dq(z, z.v);
        z.Sq[g] = -lu.solve(z.dL);
      }
    }
  }
  catch (const std::exception & ex)
  {
    PyErr_SetString(PyExc_RuntimeError, ex.what());
    return nullptr;
  }
  // the attitude: R_{k+1} = R_k exp(theta_k), theta the 4th-order Magnus term
  constexpr double GP = 0.28867513459481287; // sqrt(3) / 6
  const double c_mag = std::sqrt(3.0) / 12.0 * h * h;
  Eigen::Map<Mat3R> R0(bR.ptr());
  R0 = Eigen::Map<const Mat3R>(bR0.ptr());
  Eigen::Matrix3d Rk = R0;
  for (long k = 0; k < N; ++k)
  {
    const Eigen::Map<const Eigen::Vector3d> w1(W + 6 * k), w2(W + 6 * k + 3);
    const Eigen::Vector3d th = 0.5 * h * (w1 + w2) + c_mag * w1.cross(w2);
    if (derivs)
    {
      z.Rg[2 * k] = Rk * so3_exp((0.5 - GP) * th);
      z.Rg[2 * k + 1] = Rk * so3_exp((0.5 + GP) * th);
    }
    Rk = Rk * so3_exp(th);
    Eigen::Map<Mat3R>(bR.ptr() + 9 * (k + 1)) = Rk;
  }
  if (!derivs)
    Py_RETURN_NONE;
  // delta_phi: each Gauss point adds (h/2) R_g (S_q B0 + S_dq B1) per coefficient
  double * phi = bphi.ptr();
  std::fill(phi, phi + 3 * mn, 0.0);
  std::vector<double> acc(static_cast<size_t>(3 * mn));
  Eigen::Matrix<double, 3, Eigen::Dynamic> Mg(3, n), Pg(3, n);
  for (long k = 0; k < N; ++k)
  {
    std::fill(acc.begin(), acc.end(), 0.0);
    for (long g = 2 * k; g < 2 * k + 2; ++g)
    {
      Mg.noalias() = z.Rg[g] * z.Sq[g];
      Mg *= 0.5 * h;
      Pg.noalias() = z.Rg[g] * z.Sdq[g];
      Pg *= 0.5 * h;
      for (long kk = 0; kk < m; ++kk)
      {
        const double b0 = B0[g * m + kk], b1 = B1[g * m + kk];
        for (int r = 0; r < 3; ++r)
          for (int j = 0; j < n; ++j)
            acc[r * mn + kk * n + j] += b0 * Mg(r, j) + b1 * Pg(r, j);
      }
    }
    const double * prev = phi + k * 3 * mn;
    double * next = phi + (k + 1) * 3 * mn;
    for (Py_ssize_t i = 0; i < 3 * mn; ++i)
      next[i] = prev[i] + acc[i];
  }
  if (rates)
  {
    double * dW = bdW.ptr();
    for (Py_ssize_t g = 0; g < G2; ++g)
      for (long kk = 0; kk < m; ++kk)
      {
        const double b0 = B0[g * m + kk], b1 = B1[g * m + kk];
        for (int r = 0; r < 3; ++r)
          for (int j = 0; j < n; ++j)
            dW[(g * 3 + r) * mn + kk * n + j] = b0 * z.Sq[g](r, j) + b1 * z.Sdq[g](r, j);
      }
  }
  Py_RETURN_NONE;
}

// G = [-L I_S^-1 I_M; J_G] (6 x n, row-major into out) of the Momentum's workspace at joint
// angles q (the base at the identity): OptimalProblem.scaled_G
inline void task_matrix_at(ZeroMomentum & z, const double * q, double L, double * out)
{
  Momentum & c = *z.mom;
  const int n = c.n;
  std::memcpy(z.x.data() + 7, q, sizeof(double) * static_cast<size_t>(n));
  c.compute(z.x.data());
  for (int r = 0; r < 3; ++r)
    for (int j = 0; j < n; ++j)
    {
      double s = c.ISinv[3 * r] * c.IM[j];
      s += c.ISinv[3 * r + 1] * c.IM[n + j];
      s += c.ISinv[3 * r + 2] * c.IM[2 * n + j];
      out[r * n + j] = s * -L;
    }
  std::memcpy(out + 3 * n, c.JG, sizeof(double) * static_cast<size_t>(3 * n));
}

// G at each of the P joint vectors qs (P x n, rad) and, with fd, at q + eps e_j then q - eps e_j
// for every joint j (the reference's central differences: the same q[j] + eps, q[j] - eps):
// where(p, j, s) gives the 6 n doubles to write G into (j = -1, s = 0: at q itself; s = +-1),
// done(p, j, s, G) is called once each is written
template <class Where, class Done>
void each_task_matrix(
  ZeroMomentum & z, const double * qs, long P, double L, double eps, bool fd, Where && where,
  Done && done)
{
  const int n = z.mom->n;
  std::vector<double> q(static_cast<size_t>(n));
  for (long p = 0; p < P; ++p)
  {
    const double * qp = qs + p * n;
    double * G = where(p, -1, 0);
    task_matrix_at(z, qp, L, G);
    done(p, -1, 0, G);
    if (!fd)
      continue;
    for (int j = 0; j < n; ++j)
    {
      std::copy(qp, qp + n, q.begin());
      q[j] += eps;
      G = where(p, j, 1);
      task_matrix_at(z, q.data(), L, G);
      done(p, j, 1, G);
      q[j] = qp[j];
      q[j] -= eps;
      G = where(p, j, -1);
      task_matrix_at(z, q.data(), L, G);
      done(p, j, -1, G);
    }
  }
}

// task_matrices(P, qs, L, eps, G, plus, minus): G (P x 6 x n) at the P joint vectors qs
// (P x n, rad); with plus and minus (P x n x 6 x n, or None) also at q +- eps e_j
PyObject * ZeroMomentum_task_matrices(ZeroMomentumObject * self, PyObject * const * args, Py_ssize_t nargs)
{
  if (nargs != 7)
  {
    PyErr_SetString(PyExc_TypeError, "task_matrices(P, qs, L, eps, G, plus, minus)");
    return nullptr;
  }
  ZeroMomentum & z = *self->core;
  const int n = z.mom->n;
  long P = 0;
  double L = 0.0, eps = 0.0;
  if (!get_nsteps(args[0], P) || !get_double(args[2], L, "L") || !get_double(args[3], eps, "eps"))
    return nullptr;
  const bool fd = args[5] != Py_None;
  Buf bq, bG, bp, bm;
  if (
    !get_buf(args[1], bq, P * n, false, "qs") || !get_buf(args[4], bG, P * 6 * n, true, "G")
    || (fd && (!get_buf(args[5], bp, P * n * 6 * n, true, "plus")
               || !get_buf(args[6], bm, P * n * 6 * n, true, "minus"))))
    return nullptr;
  try
  {
    double *G = bG.ptr(), *Gp = fd ? bp.ptr() : nullptr, *Gm = fd ? bm.ptr() : nullptr;
    each_task_matrix(
      z, bq.ptr(), P, L, eps, fd,
      [&](long p, int j, int s) {
        const long at = 6 * n * (j < 0 ? p : p * n + j);
        return j < 0 ? G + at : (s > 0 ? Gp : Gm) + at;
      },
      [](long, int, int, const double *) {});
  }
  catch (const std::exception & ex)
  {
    PyErr_SetString(PyExc_RuntimeError, ex.what());
    return nullptr;
  }
  Py_RETURN_NONE;
}

// -log det(G G^T) of a 6 x n row-major G (1e3 where the determinant is not positive): the
// singularity cost's term (OptimalProblem.singularity_cost's ld, numpy's slogdet by LU)
inline double neg_logdet_gram(const double * G, int n)
{
  const Eigen::Map<const Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>> Gm(G, 6, n);
  const Eigen::Matrix<double, 6, 6> A = Gm * Gm.transpose();
  const Eigen::PartialPivLU<Eigen::Matrix<double, 6, 6>> lu(A);
  const auto & U = lu.matrixLU();
  double logabs = 0.0;
  double sign = lu.permutationP().determinant();
  for (int i = 0; i < 6; ++i)
  {
    const double u = U(i, i);
    if (!(u != 0.0) || !std::isfinite(u))
      return 1e3;
    sign *= u > 0.0 ? 1.0 : -1.0;
    logabs += std::log(std::fabs(u));
  }
  return sign > 0.0 ? -logabs : 1e3;
}

// task_logdets(P, qs, L, eps, ld, plus, minus): -log det(G G^T) of the scaled task matrix at
// the P joint vectors qs (P x n, rad) into ld (P) and, with plus and minus (P x n, or None),
// at q +- eps e_j: the singularity cost's values and central differences without the
// matrices
PyObject * ZeroMomentum_task_logdets(ZeroMomentumObject * self, PyObject * const * args,
                                     Py_ssize_t nargs)
{
  if (nargs != 7)
  {
    PyErr_SetString(PyExc_TypeError, "task_logdets(P, qs, L, eps, ld, plus, minus)");
    return nullptr;
  }
  ZeroMomentum & z = *self->core;
  const int n = z.mom->n;
  long P = 0;
  double L = 0.0, eps = 0.0;
  if (!get_nsteps(args[0], P) || !get_double(args[2], L, "L") || !get_double(args[3], eps, "eps"))
    return nullptr;
  const bool fd = args[5] != Py_None;
  Buf bq, bl, bp, bm;
  if (
    !get_buf(args[1], bq, P * n, false, "qs") || !get_buf(args[4], bl, P, true, "ld")
    || (fd && (!get_buf(args[5], bp, P * n, true, "plus")
               || !get_buf(args[6], bm, P * n, true, "minus"))))
    return nullptr;
  std::vector<double> G(static_cast<size_t>(6 * n));
  try
  {
    double *ld = bl.ptr(), *lp = fd ? bp.ptr() : nullptr, *lm = fd ? bm.ptr() : nullptr;
    each_task_matrix(
      z, bq.ptr(), P, L, eps, fd, [&](long, int, int) { return G.data(); },
      [&](long p, int j, int s, const double * g) {
        (j < 0 ? ld[p] : (s > 0 ? lp : lm)[p * n + j]) = neg_logdet_gram(g, n);
      });
  }
  catch (const std::exception & ex)
  {
    PyErr_SetString(PyExc_RuntimeError, ex.what());
    return nullptr;
  }
  Py_RETURN_NONE;
}

// ---- method tables of the fused types ------------------------------------------------------
PyMethodDef Momentum_methods[] = {
  {"compute", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(Momentum_compute)),
   METH_FASTCALL,
   "compute(state): the momentum quantities at a State (or its vector x) into the bound "
   "workspace arrays (Workspace.compute)."},
  {nullptr, nullptr, 0, nullptr}};

PyMethodDef ZeroMomentum_methods[] = {
  {"integrate",
   reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(ZeroMomentum_integrate)),
   METH_FASTCALL,
   "integrate(N, m, h, qg, dqg, B0g, B1g, R0, R, W, dphi, dW): the zero-momentum attitude "
   "along a path (4th-order Magnus) and its Jacobians (ZeroMomentumPath.evaluate)."},
  {"task_matrices",
   reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(ZeroMomentum_task_matrices)),
   METH_FASTCALL,
   "task_matrices(P, qs, L, eps, G, plus, minus): the scaled task matrices G at joint vectors "
   "and at q +- eps e_j (OptimalProblem.scaled_G)."},
  {"task_logdets",
   reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(ZeroMomentum_task_logdets)),
   METH_FASTCALL,
   "task_logdets(P, qs, L, eps, ld, plus, minus): -log det(G G^T) of the scaled task "
   "matrices at joint vectors and at q +- eps e_j (OptimalProblem.singularity_cost)."},
  {nullptr, nullptr, 0, nullptr}};

PyMethodDef Tprns_methods[] = {
  {"plan", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(Tprns_plan)),
   METH_FASTCALL,
   "plan(state, w_b, x_dot) -> PlanResult: Momentum.compute(state) and the TP-RNS/SVF step "
   "(L0 = x0_dot = 0) in one call."},
  {"step", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(Tprns_step)),
   METH_FASTCALL,
   "step(w_b, x_dot, L0, x0_dot) -> PlanResult: the TP-RNS/SVF step at the quantities of the "
   "last compute (L0, x0_dot may be None)."},
  {nullptr, nullptr, 0, nullptr}};

PyMethodDef Central_methods[] = {
  {"step",
   reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(Central_step)), METH_FASTCALL,
   "step(tick) -> code: CentralTask.step on the bound arrays (0, a fault code, or -1: "
   "run this tick through the Python reference)."},
  {nullptr, nullptr, 0, nullptr}};

PyMethodDef Joint_methods[] = {
  {"step", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(Joint_step)),
   METH_FASTCALL,
   "step(tick) -> code: JointTask.step on the bound arrays (0, or -1: run this tick "
   "through the Python reference)."},
  {nullptr, nullptr, 0, nullptr}};

PyMethodDef Loop_methods[] = {
  {"run", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(Loop_run)),
   METH_FASTCALL,
   "run(k, last, rows) -> (tick, task, code): the offline ticks after k in the paper's order "
   "(dynamics, central, joint) until `rows` log rows, `last`, a fault or a bail."},
  {nullptr, nullptr, 0, nullptr}};

bool ready_type(PyTypeObject & t, const char * name, Py_ssize_t size, newfunc tp_new,
                destructor dealloc, PyMethodDef * methods, const char * doc)
{
  t.tp_name = name;
  t.tp_basicsize = size;
  t.tp_flags = Py_TPFLAGS_DEFAULT;
  t.tp_doc = doc;
  t.tp_new = tp_new;
  t.tp_dealloc = dealloc;
  t.tp_methods = methods;
  return PyType_Ready(&t) == 0;
}

PyMethodDef module_methods[] = {
  {"servo_tick", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(mod_servo_tick)),
   METH_FASTCALL,
   "servo_tick(tau_state, q, dq, q_cmd, q_ref, dq_ref, tau_ff, kp, kd, limit, alpha, t, "
   "t_cycle): q_cmd = dq_ref (t - t_cycle) + q_ref, then one servo period (tau_state in "
   "place)."},
  {nullptr, nullptr, 0, nullptr}};

// ---- type ---------------------------------------------------------------------------------
PyObject * Engine_new(PyTypeObject * type, PyObject * args, PyObject * kwds)
{
  static const char * kwlist[] = {"urdf_xml", nullptr};
  const char * xml = nullptr;
  Py_ssize_t len = 0;
  if (!PyArg_ParseTupleAndKeywords(
        args, kwds, "s#", const_cast<char **>(kwlist), &xml, &len))
    return nullptr;
  EngineObject * self = reinterpret_cast<EngineObject *>(type->tp_alloc(type, 0));
  if (!self)
    return nullptr;
  try
  {
    self->eng = new Engine(std::string(xml, static_cast<size_t>(len)));
  }
  catch (const std::exception & ex)
  {
    Py_DECREF(self);
    PyErr_Format(PyExc_ValueError, "Pinocchio cannot build the model: %s", ex.what());
    return nullptr;
  }
  if (self->eng->n < 0 || self->eng->nq != self->eng->nv + 1)
  {
    Py_DECREF(self);
    PyErr_SetString(
      PyExc_ValueError, "the model must be a free flyer plus 1-dof joints (nq = nv + 1)");
    return nullptr;
  }
  return reinterpret_cast<PyObject *>(self);
}

void Engine_dealloc(EngineObject * self)
{
  delete self->eng;
  self->eng = nullptr;
  Py_TYPE(self)->tp_free(reinterpret_cast<PyObject *>(self));
}

PyObject * Engine_get_nq(EngineObject * self, void *)
{
  return PyLong_FromLong(self->eng->nq);
}
PyObject * Engine_get_nv(EngineObject * self, void *)
{
  return PyLong_FromLong(self->eng->nv);
}
PyObject * Engine_get_n(EngineObject * self, void *)
{
  return PyLong_FromLong(self->eng->n);
}

PyMethodDef Engine_methods[] = {
  {"advance", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(Engine_advance)),
   METH_FASTCALL,
   "advance(q, v, tau, dt, nsteps=1, fb=None): nsteps CF4 steps of dt in place on q, v."},
  {"publish", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(Engine_publish)),
   METH_FASTCALL,
   "publish(q, v, x, max_rate2, max_rate) -> int: the State vector of (q, v) into x and its "
   "fault code (0 none, 1 non-finite, 2 joint rate)."},
  {"computed_torque",
   reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(Engine_computed_torque)),
   METH_FASTCALL,
   "computed_torque(x, q_ref, dq_ref, ddq_ref, kp, kd, out) -> bool: ComputedTorque.torque "
   "at the State vector x into out; True when all finite."},
  {"run_ticks",
   reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(Engine_run_ticks)),
   METH_FASTCALL,
   "run_ticks(q, v, tau_state, q_cmd, q_ref, dq_ref, tau_ff, kp, kd, limit, alpha, dt, "
   "substeps, servo_dt, t_cycle, tick0, nticks, servo_last, max_rate2, max_rate, fb) -> "
   "(ndyn, nservo):"
   " the ticks between two control cycles (dynamics then servo per tick)."},
  {nullptr, nullptr, 0, nullptr}};

PyGetSetDef Engine_getset[] = {
  {"nq", reinterpret_cast<getter>(Engine_get_nq), nullptr, "configuration size (7 + n)",
   nullptr},
  {"nv", reinterpret_cast<getter>(Engine_get_nv), nullptr, "velocity size (6 + n)", nullptr},
  {"n", reinterpret_cast<getter>(Engine_get_n), nullptr, "number of joints", nullptr},
  {nullptr, nullptr, nullptr, nullptr, nullptr}};


PyModuleDef pinfast_module = {
  PyModuleDef_HEAD_INIT,
  "spacearm.native._pinfast",
  "Free-floating CF4 dynamics step and joint servo in C++ (Pinocchio).",
  -1,
  module_methods,
  nullptr,
  nullptr,
  nullptr,
  nullptr};

} // namespace

PyMODINIT_FUNC PyInit__pinfast(void)
{
  EngineType.tp_name = "spacearm.native._pinfast.Engine";
  EngineType.tp_basicsize = sizeof(EngineObject);
  EngineType.tp_flags = Py_TPFLAGS_DEFAULT;
  EngineType.tp_doc = "Engine(urdf_xml): free-flyer Pinocchio model (gravity zero) with the "
                      "CF4 step.";
  EngineType.tp_new = Engine_new;
  EngineType.tp_dealloc = reinterpret_cast<destructor>(Engine_dealloc);
  EngineType.tp_methods = Engine_methods;
  EngineType.tp_getset = Engine_getset;
  if (PyType_Ready(&EngineType) < 0)
    return nullptr;
  if (
    !ready_type(MomentumType, "spacearm.native._pinfast.Momentum", sizeof(MomentumObject),
                Momentum_new, reinterpret_cast<destructor>(core_dealloc<MomentumObject>), Momentum_methods,
                "Momentum(urdf_xml, ee_joint, ee_offset, mask, total_mass, arrays): the momentum "
                "quantities of a Workspace in one pass.")
    || !ready_type(TprnsType, "spacearm.native._pinfast.Tprns", sizeof(TprnsObject), Tprns_new,
                   reinterpret_cast<destructor>(core_dealloc<TprnsObject>), Tprns_methods,
                   "Tprns(momentum, sigma0_I, sigma0_J, nu, reactionless, params, result, "
                   "arrays): TP-RNS with SVF fused with the momentum quantities.")
    || !ready_type(CentralType, "spacearm.native._pinfast.Central", sizeof(CentralObject),
                   Central_new, reinterpret_cast<destructor>(core_dealloc<CentralObject>), Central_methods,
                   "Central(momentum, ct_engine, planner, plan_cb, arrays, settings): the central "
                   "task's cycle.")
    || !ready_type(JointType, "spacearm.native._pinfast.Joint", sizeof(JointObject), Joint_new,
                   reinterpret_cast<destructor>(core_dealloc<JointObject>), Joint_methods,
                   "Joint(momentum, shared, arrays, settings): the joint task's tick.")
    || !ready_type(LoopType, "spacearm.native._pinfast.Loop", sizeof(LoopObject), Loop_new,
                   reinterpret_cast<destructor>(core_dealloc<LoopObject>), Loop_methods,
                   "Loop(engine, central, joint, arrays, settings): the offline ticks.")
    || !ready_type(ZeroMomentumType, "spacearm.native._pinfast.ZeroMomentum", sizeof(ZeroMomentumObject),
                   ZeroMomentum_new, reinterpret_cast<destructor>(core_dealloc<ZeroMomentumObject>), ZeroMomentum_methods,
                   "ZeroMomentum(momentum): the global planner's zero-momentum path integration "
                   "and task matrices over a Momentum's model."))
    return nullptr;
  PyObject * m = PyModule_Create(&pinfast_module);
  if (!m)
    return nullptr;
  Py_INCREF(&EngineType);
  if (PyModule_AddObject(m, "Engine", reinterpret_cast<PyObject *>(&EngineType)) < 0)
  {
    Py_DECREF(&EngineType);
    Py_DECREF(m);
    return nullptr;
  }
  struct
  {
    PyTypeObject * type;
    const char * name;
  } fused[] = {{&MomentumType, "Momentum"}, {&TprnsType, "Tprns"}, {&CentralType, "Central"},
               {&JointType, "Joint"}, {&LoopType, "Loop"},
               {&ZeroMomentumType, "ZeroMomentum"}};
  for (auto & f : fused)
  {
    Py_INCREF(f.type);
    if (PyModule_AddObject(m, f.name, reinterpret_cast<PyObject *>(f.type)) < 0)
    {
      Py_DECREF(f.type);
      Py_DECREF(m);
      return nullptr;
    }
  }
  PyModule_AddStringConstant(m, "PINOCCHIO_VERSION", PINOCCHIO_VERSION);
  return m;
}
