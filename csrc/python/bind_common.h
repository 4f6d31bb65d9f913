/* Strict buffer helpers shared by the binding files: float64, C-contiguous, right shape, or a
 * TypeError / ValueError that names the argument. Nothing is converted silently. */
#ifndef IMU_BIND_COMMON_H
#define IMU_BIND_COMMON_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>
#include <string.h>

#include "imucore/status.h"

/* A float64 C-contiguous buffer borrowed from a Python object. */
typedef struct imu_py_array {
  Py_buffer view;
  int held;     /* 1 when view must be released */
  double *data; /* view.buf */
  size_t rows;  /* shape[0] (1 for a 0-d view) */
  size_t cols;  /* shape[1], or 1 for a 1-d array */
  int ndim;
} imu_py_array;

/* Get a float64 C-contiguous buffer with ndim 1 or 2 (min_ndim..max_ndim). writable asks for a
 * writable buffer (outputs). Returns 0 on success, -1 with a Python exception set. */
static inline int imu_py_get_array(PyObject *obj, const char *name, int min_ndim, int max_ndim,
                                   int writable, imu_py_array *out) {
  int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
  out->held = 0;
  if (obj == NULL || obj == Py_None) {
    PyErr_Format(PyExc_TypeError, "%s: expected a float64 array, got None", name);
    return -1;
  }
  if (PyObject_GetBuffer(obj, &out->view, flags) != 0) {
    PyErr_Clear();
    PyErr_Format(PyExc_TypeError,
                 "%s: expected a C-contiguous%s float64 array (numpy.ascontiguousarray(x, "
                 "dtype=numpy.float64)), got %s",
                 name, writable ? " writable" : "", Py_TYPE(obj)->tp_name);
    return -1;
  }
  out->held = 1;
  if (out->view.format == NULL || out->view.format[0] != 'd' || out->view.format[1] != '\0' ||
      out->view.itemsize != 8) {
    PyErr_Format(PyExc_TypeError, "%s: expected dtype float64, got format '%s'", name,
                 out->view.format ? out->view.format : "?");
    PyBuffer_Release(&out->view);
    out->held = 0;
    return -1;
  }
  if (out->view.ndim < min_ndim || out->view.ndim > max_ndim) {
    PyErr_Format(PyExc_ValueError, "%s: expected %d to %d dimensions, got %d", name, min_ndim,
                 max_ndim, out->view.ndim);
    PyBuffer_Release(&out->view);
    out->held = 0;
    return -1;
  }
  out->ndim = out->view.ndim;
  out->data = (double *)out->view.buf;
  out->rows = out->view.ndim >= 1 ? (size_t)out->view.shape[0] : 1;
  out->cols = out->view.ndim >= 2 ? (size_t)out->view.shape[1] : 1;
  return 0;
}

static inline void imu_py_release(imu_py_array *a) {
  if (a->held) {
    PyBuffer_Release(&a->view);
    a->held = 0;
  }
}

/* Check an array has exactly (rows, cols); cols == 0 means a 1-d array of rows. */
static inline int imu_py_check_shape(const imu_py_array *a, const char *name, size_t rows,
                                     size_t cols) {
  int ok = cols == 0 ? (a->ndim == 1 && a->rows == rows)
                     : (a->ndim == 2 && a->rows == rows && a->cols == cols);
  if (!ok) {
    if (cols == 0) {
      PyErr_Format(PyExc_ValueError, "%s: expected shape (%zu,), got %zu x %zu (ndim %d)", name,
                   rows, a->rows, a->cols, a->ndim);
    } else {
      PyErr_Format(PyExc_ValueError, "%s: expected shape (%zu, %zu), got %zu x %zu (ndim %d)", name,
                   rows, cols, a->rows, a->cols, a->ndim);
    }
    return -1;
  }
  return 0;
}

/* 1 when a buffer format is a signed 8-byte integer in the host's byte order ('q', or 'l' where
 * long is 8 bytes; no prefix, '@' or '='): what the atomics and
 * the CSV parse write. */
static inline int imu_py_is_int64_format(const char *format) {
  if (format == NULL) {
    return 0;
  }
  if (*format == '@' || *format == '=') {
    ++format;
  }
  return strcmp(format, "q") == 0 || (strcmp(format, "l") == 0 && sizeof(long) == 8);
}

/* Turn a non-OK status into a ValueError naming the C function. Returns NULL for convenience. */
static inline PyObject *imu_py_status_error(imu_status st, const char *func) {
  PyErr_Format(PyExc_ValueError, "%s: %s (status %d)", func, imu_status_str(st), (int)st);
  return NULL;
}

/* Each binding file adds its functions to the module. */
int imu_py_add_allan(PyObject *module);
int imu_py_add_kf(PyObject *module);
int imu_py_add_ekf_thesis(PyObject *module);
int imu_py_add_ahrs(PyObject *module);
int imu_py_add_csv(PyObject *module);

#endif /* IMU_BIND_COMMON_H */
