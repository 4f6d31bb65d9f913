/* Binding for the modern attitude estimator of csrc/ (see include/imucore/ahrs.h). Strict float64
 * C-contiguous buffers, shapes checked with errors naming the argument, the GIL released around
 * the C call. Parameters travel as a dict {field name: float}; missing fields take the C
 * defaults, unknown names raise. */
#include "bind_common.h"

#include <stddef.h>
#include <string.h>

#include "imucore/ahrs.h"

typedef struct ahrs_field {
  const char *name;
  size_t offset;
} ahrs_field;

#define AHRS_FIELD(f)                                                                              \
  { #f, offsetof(imu_ahrs_params, f) }
static const ahrs_field ahrs_fields[] = {
    AHRS_FIELD(tau_acc),         AHRS_FIELD(tau_acc_rest),      AHRS_FIELD(tau_mag),
    AHRS_FIELD(gyr_noise),       AHRS_FIELD(acc_noise),         AHRS_FIELD(rest_k),
    AHRS_FIELD(rest_gyr_floor),  AHRS_FIELD(rest_acc_floor),    AHRS_FIELD(rest_tau),
    AHRS_FIELD(rest_min_time),   AHRS_FIELD(bias_tau_rest),     AHRS_FIELD(bias_tau_motion),
    AHRS_FIELD(bias_sigma_init), AHRS_FIELD(bias_sigma_motion), AHRS_FIELD(bias_drift),
    AHRS_FIELD(bias_mag),        AHRS_FIELD(bias_acc_th),       AHRS_FIELD(bias_max),
    AHRS_FIELD(mag_norm_th),     AHRS_FIELD(mag_dip_th),        AHRS_FIELD(mag_ref_tau),
    AHRS_FIELD(mag_new_time),    AHRS_FIELD(mag_new_min_gyr),   AHRS_FIELD(mag_delay),
    AHRS_FIELD(mag_delay_auto),  AHRS_FIELD(mag_gyr_ref),       AHRS_FIELD(tau_mag_min),
    AHRS_FIELD(mag_head_th),     AHRS_FIELD(mag_head_tau),      AHRS_FIELD(mag_reject_max),
    AHRS_FIELD(rest_bias_th),    AHRS_FIELD(rest_kalman),       AHRS_FIELD(mag_hi_tau),
    AHRS_FIELD(mag_hi_time),     AHRS_FIELD(rest_clip),         AHRS_FIELD(mag_lin_ref),
    AHRS_FIELD(tau_mag_offline),
};
#define AHRS_NFIELDS (sizeof(ahrs_fields) / sizeof(ahrs_fields[0]))

static double *field_ptr(imu_ahrs_params *p, size_t i) {
  return (double *)((char *)p + ahrs_fields[i].offset);
}

PyDoc_STRVAR(ahrs_defaults_doc,
             "ahrs_defaults() -> dict\n\n"
             "The C defaults imu_ahrs_params_default as {field: float} (units in ahrs.h).");

static PyObject *py_ahrs_defaults(PyObject *self, PyObject *noargs) {
  PyObject *d;
  size_t i;
  imu_ahrs_params p = imu_ahrs_params_default;
  (void)self;
  (void)noargs;
  d = PyDict_New();
  if (d == NULL) {
    return NULL;
  }
  for (i = 0; i < AHRS_NFIELDS; ++i) {
    PyObject *v = PyFloat_FromDouble(*field_ptr(&p, i));
    if (v == NULL || PyDict_SetItemString(d, ahrs_fields[i].name, v) != 0) {
      Py_XDECREF(v);
      Py_DECREF(d);
      return NULL;
    }
    Py_DECREF(v);
  }
  return d;
}

static int params_from_dict(PyObject *obj, imu_ahrs_params *p) {
  PyObject *key, *value;
  Py_ssize_t pos = 0;
  *p = imu_ahrs_params_default;
  if (obj == Py_None) {
    return 0;
  }
  if (!PyDict_Check(obj)) {
    PyErr_Format(PyExc_TypeError, "params: expected a dict or None, got %s", Py_TYPE(obj)->tp_name);
    return -1;
  }
  while (PyDict_Next(obj, &pos, &key, &value)) {
    const char *name;
    size_t i;
    double v;
    if (!PyUnicode_Check(key)) {
      PyErr_SetString(PyExc_TypeError, "params: keys must be str");
      return -1;
    }
    name = PyUnicode_AsUTF8(key);
    if (name == NULL) {
      return -1;
    }
    for (i = 0; i < AHRS_NFIELDS; ++i) {
      if (strcmp(name, ahrs_fields[i].name) == 0) {
        break;
      }
    }
    if (i == AHRS_NFIELDS) {
      PyErr_Format(PyExc_ValueError, "params: unknown field '%s'", name);
      return -1;
    }
    if (!PyFloat_Check(value) && !PyLong_Check(value)) {
      PyErr_Format(PyExc_TypeError, "params['%s']: expected a number, got %s", name,
                   Py_TYPE(value)->tp_name);
      return -1;
    }
    v = PyFloat_AsDouble(value);
    if (v == -1.0 && PyErr_Occurred()) {
      return -1;
    }
    *field_ptr(p, i) = v;
  }
  return 0;
}

PyDoc_STRVAR(ahrs_run_doc,
             "ahrs_run(acc, gyr, mag, fs, params, offline, q_out, bias_out, flags_out) -> float\n\n"
             "acc (m/s^2), gyr (rad/s): (n, 3) float64; mag: (n, 3) float64 or None (6-axis). "
             "fs: Hz. params: dict or None (C defaults). offline: forward-backward. q_out: "
             "writable (n, 4) float64 wxyz sensor->ENU; bias_out: writable (n, 3) float64 rad/s "
             "or None; flags_out: writable (n,) uint8 or None (bits 1 rest, 2 mag disturbed, 4 "
             "new field). Returns the magnetometer lag used or, with mag_delay_auto, measured "
             "(s).");

static PyObject *py_ahrs_run(PyObject *self, PyObject *args) {
  PyObject *oacc, *ogyr, *omag, *oparams, *oq, *ob, *of;
  double fs;
  int offline;
  imu_py_array a[5];
  Py_buffer fview;
  int fheld = 0;
  uint8_t *flags = NULL;
  imu_ahrs_params prm;
  imu_ahrs_state st;
  imu_status status = IMU_OK;
  double delay = 0.0;
  size_t n, i;
  (void)self;
  for (i = 0; i < 5; ++i) {
    a[i].held = 0;
    a[i].data = NULL;
  }
  if (!PyArg_ParseTuple(args, "OOOdOpOOO:ahrs_run", &oacc, &ogyr, &omag, &fs, &oparams, &offline,
                        &oq, &ob, &of)) {
    return NULL;
  }
  if (params_from_dict(oparams, &prm) != 0) {
    return NULL;
  }
  if (imu_py_get_array(oacc, "acc", 2, 2, 0, &a[0]) != 0) {
    goto fail;
  }
  n = a[0].rows;
  if (imu_py_check_shape(&a[0], "acc", n, 3) != 0 ||
      imu_py_get_array(ogyr, "gyr", 2, 2, 0, &a[1]) != 0 ||
      imu_py_check_shape(&a[1], "gyr", n, 3) != 0) {
    goto fail;
  }
  if (omag != Py_None && (imu_py_get_array(omag, "mag", 2, 2, 0, &a[2]) != 0 ||
                          imu_py_check_shape(&a[2], "mag", n, 3) != 0)) {
    goto fail;
  }
  if (imu_py_get_array(oq, "q_out", 2, 2, 1, &a[3]) != 0 ||
      imu_py_check_shape(&a[3], "q_out", n, 4) != 0) {
    goto fail;
  }
  if (ob != Py_None && (imu_py_get_array(ob, "bias_out", 2, 2, 1, &a[4]) != 0 ||
                        imu_py_check_shape(&a[4], "bias_out", n, 3) != 0)) {
    goto fail;
  }
  if (of != Py_None) {
    if (PyObject_GetBuffer(of, &fview, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) != 0) {
      PyErr_Clear();
      PyErr_SetString(PyExc_TypeError, "flags_out: expected a writable C-contiguous uint8 array");
      goto fail;
    }
    fheld = 1;
    if (fview.format == NULL || fview.format[0] != 'B' || fview.format[1] != '\0' ||
        fview.ndim != 1 || (size_t)fview.shape[0] != n) {
      PyErr_Format(PyExc_ValueError, "flags_out: expected a uint8 array of shape (%zu,)", n);
      goto fail;
    }
    flags = (uint8_t *)fview.buf;
  }
  Py_BEGIN_ALLOW_THREADS;
  if (offline) {
    status = imu_ahrs_offline(&prm, fs, n, a[0].data, a[1].data, a[2].data, a[3].data, a[4].data,
                              flags, &delay);
  } else {
    status = imu_ahrs_init(&st, &prm, fs);
    if (status == IMU_OK) {
      status = imu_ahrs_batch(&st, n, a[0].data, a[1].data, a[2].data, a[3].data, a[4].data, flags);
    }
    if (status == IMU_OK) {
      if (prm.mag_delay_auto != 0.0) {
        status = imu_ahrs_mag_delay(&st, &delay);
      } else {
        delay = prm.mag_delay;
      }
    }
  }
  Py_END_ALLOW_THREADS;
  for (i = 0; i < 5; ++i) {
    imu_py_release(&a[i]);
  }
  if (fheld) {
    PyBuffer_Release(&fview);
  }
  if (status != IMU_OK) {
    return imu_py_status_error(status, offline ? "imu_ahrs_offline" : "imu_ahrs_batch");
  }
  return PyFloat_FromDouble(delay);
fail:
  for (i = 0; i < 5; ++i) {
    imu_py_release(&a[i]);
  }
  if (fheld) {
    PyBuffer_Release(&fview);
  }
  return NULL;
}

static PyMethodDef ahrs_methods[] = {
    {"ahrs_defaults", py_ahrs_defaults, METH_NOARGS, ahrs_defaults_doc},
    {"ahrs_run", py_ahrs_run, METH_VARARGS, ahrs_run_doc},
    {NULL, NULL, 0, NULL}};

int imu_py_add_ahrs(PyObject *module) { return PyModule_AddFunctions(module, ahrs_methods); }
