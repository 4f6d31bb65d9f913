/* Binding for the thesis EKF (see include/imucore/ekf_thesis.h). */
#include "bind_common.h"
#include "imucore/ekf_thesis.h"

static PyObject *py_ekf_thesis(PyObject *self, PyObject *args, PyObject *kwargs) {
  static char *kwlist[] = {"acc",
                           "gyr",
                           "mag",
                           "dt",
                           "t",
                           "q_out",
                           "bias_out",
                           "q_bias",
                           "q_quat",
                           "r_acc",
                           "r_mag",
                           "p0",
                           "init_from_sample",
                           NULL};
  PyObject *acc_obj, *gyr_obj, *mag_obj, *t_obj, *q_obj, *b_obj = Py_None;
  double dt;
  imu_ekf_thesis_params params = IMU_EKF_THESIS_PARAMS_DEFAULT;
  int init_from_sample = 0;
  imu_py_array acc, gyr, mag, t, q, b;
  imu_ekf_thesis_state state;
  imu_status st;
  size_t n, done = 0;
  PyObject *result = NULL;
  (void)self;
  if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OOOdOO|Odddddp:ekf_thesis", kwlist, &acc_obj,
                                   &gyr_obj, &mag_obj, &dt, &t_obj, &q_obj, &b_obj, &params.q_bias,
                                   &params.q_quat, &params.r_acc, &params.r_mag, &params.p0,
                                   &init_from_sample)) {
    return NULL;
  }
  params.init_from_sample = init_from_sample;
  params.use_mag = mag_obj != Py_None;
  acc.held = gyr.held = mag.held = t.held = q.held = b.held = 0;
  if (imu_py_get_array(acc_obj, "acc", 2, 2, 0, &acc) != 0) {
    goto done;
  }
  n = acc.rows;
  if (imu_py_check_shape(&acc, "acc", n, 3) != 0 ||
      imu_py_get_array(gyr_obj, "gyr", 2, 2, 0, &gyr) != 0 ||
      imu_py_check_shape(&gyr, "gyr", n, 3) != 0) {
    goto done;
  }
  if (mag_obj != Py_None && (imu_py_get_array(mag_obj, "mag", 2, 2, 0, &mag) != 0 ||
                             imu_py_check_shape(&mag, "mag", n, 3) != 0)) {
    goto done;
  }
  if (t_obj != Py_None &&
      (imu_py_get_array(t_obj, "t", 1, 1, 0, &t) != 0 || imu_py_check_shape(&t, "t", n, 0) != 0)) {
    goto done;
  }
  if (imu_py_get_array(q_obj, "q_out", 2, 2, 1, &q) != 0 ||
      imu_py_check_shape(&q, "q_out", n, 4) != 0) {
    goto done;
  }
  if (b_obj != Py_None && (imu_py_get_array(b_obj, "bias_out", 2, 2, 1, &b) != 0 ||
                           imu_py_check_shape(&b, "bias_out", n, 3) != 0)) {
    goto done;
  }
  st = imu_ekf_thesis_init(&state, &params);
  if (st != IMU_OK) {
    imu_py_status_error(st, "imu_ekf_thesis_init");
    goto done;
  }
  Py_BEGIN_ALLOW_THREADS st =
      imu_ekf_thesis_run(&state, &params, acc.data, gyr.data, mag.held ? mag.data : NULL, n, dt,
                         t.held ? t.data : NULL, q.data, b.held ? b.data : NULL, &done);
  Py_END_ALLOW_THREADS if (st == IMU_ERR_NONFINITE) {
    PyErr_Format(PyExc_ValueError, "imu_ekf_thesis_run: non-finite input at row %zu", done);
    goto done;
  }
  if (st == IMU_ERR_VALUE && t.held && done > 0) {
    PyErr_Format(PyExc_ValueError, "imu_ekf_thesis_run: t not strictly increasing at row %zu",
                 done);
    goto done;
  }
  if (st != IMU_OK) {
    imu_py_status_error(st, "imu_ekf_thesis_run");
    goto done;
  }
  Py_INCREF(Py_None);
  result = Py_None;
done:
  imu_py_release(&acc);
  imu_py_release(&gyr);
  imu_py_release(&mag);
  imu_py_release(&t);
  imu_py_release(&q);
  imu_py_release(&b);
  return result;
}

static PyMethodDef ekf_thesis_methods[] = {
    {"ekf_thesis", (PyCFunction)(void (*)(void))py_ekf_thesis, METH_VARARGS | METH_KEYWORDS,
     "ekf_thesis(acc, gyr, mag, dt, t, q_out, bias_out=None, q_bias=0.2, q_quat=0.0, r_acc=5e5, "
     "r_mag=1e7, p0=1e8, init_from_sample=False)\n\n"
     "Watson's 2013 quaternion + gyro-bias EKF over n samples. acc, gyr (rad/s), mag: (n, 3) "
     "float64 (mag None for 6-axis); dt: step in s; t: (n,) timestamps in s or None (fixed dt); "
     "q_out: (n, 4) wxyz sensor->ENU, written; bias_out: (n, 3) rad/s or None. Variances per step "
     "(Watson's defaults). GIL released."},
    {NULL, NULL, 0, NULL}};

int imu_py_add_ekf_thesis(PyObject *module) {
  return PyModule_AddFunctions(module, ekf_thesis_methods);
}
