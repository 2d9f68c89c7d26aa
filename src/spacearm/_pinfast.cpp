// spacearm._pinfast: the free-floating CF4 forward-dynamics step (and the joint servo) in C++.
//
// A CPython extension (plain C API, buffer protocol; no pybind11 / boost.python) over
// Pinocchio's C++ API. It mirrors, operation for operation, the Python hot path
// ``spacearm.sim.dynamics.FreeFloatingDynamics.advance`` (CF4 of Celledoni, Marthinsen and
// Owren, 4 ABA + 5 exponentials per step; see that module's docstring for the scheme) and
// ``spacearm.sim.servo.JointServo.step``, so that both paths agree to rounding (~1e-15 per step).
//
//   Engine(urdf_xml)                            free-flyer root, gravity zero
//   .advance(q, v, tau, dt, nsteps=1, fb=None)  nsteps CF4 steps in place on q (7+n), v (6+n)
//   .servo_advance(q, v, tau_state, q_cmd, dq_cmd, tau_ff, kp, kd, limit, alpha, dt,
//                  nticks=1, substeps=1, fb=None)
//                                               nticks x [one servo period on the measured
//                                               q[7:], v[6:] (tau_state updated in place),
//                                               then substeps CF4 steps of dt holding it]
//   .nq, .nv, .n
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
#include "pinocchio/algorithm/joint-configuration.hpp"
#include "pinocchio/multibody.hpp"
#include "pinocchio/parsers/urdf.hpp"

namespace {

using Eigen::VectorXd;
typedef Eigen::Ref<const VectorXd> CRef;

struct Engine
{
  pinocchio::Model model;
  pinocchio::Data data;
  int nq = 0, nv = 0, n = 0;
  VectorXd q0, Y2, Y3, Y4, Y5, qout;        // nq
  VectorXd v0, tf, hv, V, tmp, K0, K1, K2;  // nv
  VectorXd u, e;                            // n (servo)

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

  // servo: y <- y + alpha (clip(kp (q_cmd - q) + kd (dq_cmd - dq) + ff) - y), q = q0[7:]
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
    const double * qj = q0.data() + 7;
    const double * dqj = v0.data() + 6;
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

PyObject * Engine_servo_advance(EngineObject * self, PyObject * const * args, Py_ssize_t nargs)
{
  if (nargs < 11 || nargs > 14)
  {
    PyErr_SetString(
      PyExc_TypeError, "servo_advance(q, v, tau_state, q_cmd, dq_cmd, tau_ff, kp, kd, limit, "
                       "alpha, dt, nticks=1, substeps=1, fb=None)");
    return nullptr;
  }
  Engine & E = *self->eng;
  const Py_ssize_t n = E.n;
  Buf bq, bv, by, bqc, bdqc, bff, bkp, bkd, blim, bf;
  double alpha, h;
  long k = 1, sub = 1;
  if (
    !get_buf(args[0], bq, E.nq, true, "q") || !get_buf(args[1], bv, E.nv, true, "v")
    || !get_buf(args[2], by, n, true, "tau_state") || !get_buf(args[3], bqc, n, false, "q_cmd")
    || !get_buf(args[4], bdqc, n, false, "dq_cmd"))
    return nullptr;
  const double * ff = nullptr;
  if (args[5] != Py_None)
  {
    if (!get_buf(args[5], bff, n, false, "tau_ff"))
      return nullptr;
    ff = bff.ptr();
  }
  if (
    !get_buf(args[6], bkp, n, false, "kp") || !get_buf(args[7], bkd, n, false, "kd")
    || !get_buf(args[8], blim, n, false, "limit") || !get_double(args[9], alpha, "alpha")
    || !get_double(args[10], h, "dt"))
    return nullptr;
  if (nargs > 11 && !get_nsteps(args[11], k))
    return nullptr;
  if (nargs > 12 && !get_nsteps(args[12], sub))
    return nullptr;
  const double * W = nullptr;
  if (nargs > 13 && args[13] != Py_None)
  {
    if (!get_buf(args[13], bf, 6, false, "fb"))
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
    double * y = by.ptr();
    E.q0 = Eigen::Map<const VectorXd>(bq.ptr(), E.nq);
    E.v0 = Eigen::Map<const VectorXd>(bv.ptr(), E.nv);
    for (long s = 0; s < k; ++s)
    {
      E.servo(y, bqc.ptr(), bdqc.ptr(), ff, bkp.ptr(), bkd.ptr(), blim.ptr(), alpha);
      E.tf.tail(n) = Eigen::Map<const VectorXd>(y, n);
      for (long j = 0; j < sub; ++j)
      {
        E.cf4(h, W);
        E.q0.swap(E.qout);
      }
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
  {"servo_advance",
   reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(Engine_servo_advance)),
   METH_FASTCALL,
   "servo_advance(q, v, tau_state, q_cmd, dq_cmd, tau_ff, kp, kd, limit, alpha, dt, nticks=1, "
   "substeps=1, fb=None): nticks times: one servo period (tau_state in place), then substeps "
   "CF4 steps of dt holding that torque."},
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
  "spacearm._pinfast",
  "Free-floating CF4 dynamics step and joint servo in C++ (Pinocchio).",
  -1,
  nullptr,
  nullptr,
  nullptr,
  nullptr,
  nullptr};

} // namespace

PyMODINIT_FUNC PyInit__pinfast(void)
{
  EngineType.tp_name = "spacearm._pinfast.Engine";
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
