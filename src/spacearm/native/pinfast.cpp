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
#include <exception>
#include <new>
#include <string>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "pinocchio/algorithm/aba.hpp"
#include "pinocchio/algorithm/crba.hpp"
#include "pinocchio/algorithm/rnea.hpp"
#include "pinocchio/algorithm/joint-configuration.hpp"
#include "pinocchio/multibody.hpp"
#include "pinocchio/parsers/urdf.hpp"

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
    return pinocchio::aba(model, data, q, v, tf, pinocchio::Convention::LOCAL);
#else
    return pinocchio::aba(
      model, data, CRef(q), CRef(v), CRef(tf), pinocchio::Convention::LOCAL);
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

PyTypeObject EngineType = {PyVarObject_HEAD_INIT(nullptr, 0)};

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
  PyModule_AddStringConstant(m, "PINOCCHIO_VERSION", PINOCCHIO_VERSION);
  return m;
}
