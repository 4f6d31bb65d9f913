/* Python binding of imu_csv_numbers (include/imucore/csvnum.h): a numeric CSV body into
 * caller-owned numpy columns, GIL released. */
#include "bind_common.h"

#include <stdint.h>

#include "imucore/csvnum.h"

/* Most fields a row may have here (a wider text goes to the general reader). */
#define CSV_MAX_FIELDS 256

/* The targets argument: a tuple with one entry a field, None (skipped) or (array, column) or
 * (array, column, kind): a writable C-contiguous float64 (cap,) array (column 0) or (cap, k)
 * array, the column the field goes to (its stride k), and the field's IMU_CSV_* kind.
 * The views to release get held[j] = 1. 0, or -1 with an exception. */
static int get_targets(PyObject *targets, Py_buffer *views, int *held, double **ptr, size_t *stride,
                       unsigned char *kind, size_t *n, size_t *cap) {
  if (!PyTuple_Check(targets) || PyTuple_GET_SIZE(targets) < 1 ||
      PyTuple_GET_SIZE(targets) > CSV_MAX_FIELDS) {
    PyErr_Format(PyExc_TypeError,
                 "targets: expected a tuple of 1 to %d entries (None or (array, column)), one a "
                 "field",
                 CSV_MAX_FIELDS);
    return -1;
  }
  *n = (size_t)PyTuple_GET_SIZE(targets);
  *cap = SIZE_MAX;
  for (size_t j = 0; j < *n; ++j) {
    PyObject *t = PyTuple_GET_ITEM(targets, (Py_ssize_t)j), *arr;
    Py_ssize_t column;
    int field_kind = IMU_CSV_NUMBER;
    ptr[j] = NULL;
    stride[j] = 1;
    kind[j] = IMU_CSV_NUMBER;
    if (t == Py_None) {
      continue;
    }
    if (!PyTuple_Check(t) || !PyArg_ParseTuple(t, "On|i", &arr, &column, &field_kind)) {
      PyErr_Format(PyExc_TypeError, "targets[%zu]: expected None or (array, column[, kind])", j);
      return -1;
    }
    imu_py_array a;
    if (imu_py_get_array(arr, "targets[j][0]", 1, 2, 1, &a) != 0) {
      return -1;
    }
    views[j] = a.view;
    held[j] = 1;
    if (column < 0 || (size_t)column >= a.cols) {
      PyErr_Format(PyExc_ValueError, "targets[%zu]: column %zd of an array of %zu columns", j,
                   column, a.cols);
      return -1;
    }
    if (*cap != SIZE_MAX && a.rows != *cap) {
      PyErr_Format(PyExc_ValueError, "targets[%zu]: %zu rows, the arrays before it %zu", j, a.rows,
                   *cap);
      return -1;
    }
    *cap = a.rows;
    ptr[j] = a.data + column;
    stride[j] = a.cols;
    if (field_kind < IMU_CSV_NUMBER || field_kind > IMU_CSV_NULLABLE) {
      PyErr_Format(PyExc_ValueError, "targets[%zu]: kind %d is not 0, 1 or 2", j, field_kind);
      return -1;
    }
    kind[j] = (unsigned char)field_kind;
  }
  if (*cap == SIZE_MAX) {
    PyErr_SetString(PyExc_ValueError, "targets: every field is skipped (None)");
    return -1;
  }
  return 0;
}

static void release_columns(Py_buffer *views, const int *held, size_t n) {
  for (size_t j = 0; j < n; ++j) {
    if (held[j]) {
      PyBuffer_Release(&views[j]);
    }
  }
}

/* The int64 column of the int field: writable, aligned, C-contiguous, cap entries. */
static int get_ints(PyObject *obj, size_t cap, Py_buffer *view) {
  if (PyObject_GetBuffer(obj, view, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) != 0) {
    return -1;
  }
  if (view->itemsize != 8 || !imu_py_is_int64_format(view->format) ||
      (size_t)view->len != 8 * cap || (uintptr_t)view->buf % 8 != 0) {
    PyErr_Format(PyExc_ValueError, "ints: expected a writable, aligned (%zu,) int64 array", cap);
    PyBuffer_Release(view);
    return -1;
  }
  return 0;
}

PyDoc_STRVAR(csv_numbers_doc,
             "csv_numbers(text, delimiter, targets, int_field=-1, ints=None)\n"
             "    -> (rows, all_int, stop, complete)\n\n"
             "Parse the numeric CSV rows of text (a bytes-like body, no header) into arrays:\n"
             "targets has one entry a field, None (skipped) or (array, column[, kind]) with\n"
             "array a writable C-contiguous float64 (cap,) or (cap, k) array (every array the\n"
             "same cap), column the one the field fills, kind 0 for a number, 1 for a field\n"
             "that must be exactly 0 or 1 (read as 0.0 / 1.0), 2 for a number or a null token\n"
             "(read as NaN). Field int_field (-1: none) is also read as\n"
             "int64 into ints ((cap,) int64); all_int tells whether every one of its values was\n"
             "an integer. complete is False when a row is not in the strict numeric form of\n"
             "imucore/csvnum.h (stop: its offset in text; rows: the rows before it); a text with\n"
             "more rows than cap raises ValueError. Every number is the correctly rounded double.");

static PyObject *py_csv_numbers(PyObject *self, PyObject *args, PyObject *kw) {
  (void)self;
  static char *kwlist[] = {"text", "delimiter", "targets", "int_field", "ints", NULL};
  Py_buffer text;
  const char *delim;
  Py_ssize_t delim_len, int_field = -1;
  PyObject *cols, *ints_obj = Py_None;
  if (!PyArg_ParseTupleAndKeywords(args, kw, "y*y#O!|nO", kwlist, &text, &delim, &delim_len,
                                   &PyTuple_Type, &cols, &int_field, &ints_obj)) {
    return NULL;
  }
  Py_buffer views[CSV_MAX_FIELDS], ints_view;
  int held[CSV_MAX_FIELDS], ints_held = 0;
  double *ptr[CSV_MAX_FIELDS];
  size_t stride[CSV_MAX_FIELDS], n = 0, cap = 0;
  unsigned char kinds[CSV_MAX_FIELDS];
  PyObject *result = NULL;
  memset(held, 0, sizeof held);
  if (delim_len != 1) {
    PyErr_SetString(PyExc_ValueError, "delimiter: expected one byte");
    goto done;
  }
  if (get_targets(cols, views, held, ptr, stride, kinds, &n, &cap) != 0) {
    goto done;
  }
  if (int_field >= 0) {
    if ((size_t)int_field >= n || ptr[int_field] == NULL || stride[int_field] != 1 ||
        ints_obj == Py_None) {
      PyErr_SetString(
          PyExc_ValueError,
          "int_field: expected the index of a read field (not None) of a (cap,) array, with ints");
      goto done;
    }
    if (get_ints(ints_obj, cap, &ints_view) != 0) {
      goto done;
    }
    ints_held = 1;
  }
  imu_csv_columns out = {ptr,
                         stride,
                         n,
                         cap,
                         int_field >= 0 ? (size_t)int_field : SIZE_MAX,
                         ints_held ? (int64_t *)ints_view.buf : NULL,
                         kinds};
  imu_csv_result res = {0, 0, 0};
  imu_status st;
  Py_BEGIN_ALLOW_THREADS st =
      imu_csv_numbers((const char *)text.buf, (size_t)text.len, delim[0], &out, &res);
  Py_END_ALLOW_THREADS if (st == IMU_ERR_SIZE) {
    PyErr_Format(PyExc_ValueError, "csv_numbers: more rows than the columns' %zu", cap);
    goto done;
  }
  if (st != IMU_OK && st != IMU_ERR_VALUE) {
    imu_py_status_error(st, "imu_csv_numbers");
    goto done;
  }
  result = Py_BuildValue("(nOnO)", (Py_ssize_t)res.rows, res.all_int ? Py_True : Py_False,
                         (Py_ssize_t)res.stop, st == IMU_OK ? Py_True : Py_False);
done:
  release_columns(views, held, n);
  if (ints_held) {
    PyBuffer_Release(&ints_view);
  }
  PyBuffer_Release(&text);
  return result;
}

PyDoc_STRVAR(csv_census_doc,
             "csv_census(text, count_byte, marks) -> (count, found)\n\n"
             "One pass over text (bytes-like): how many times the one byte count_byte occurs (a\n"
             "text's line feeds) and which of the bytes of marks (at most 8) occur: bit k of\n"
             "found for marks[k]. Without the GIL.");

static PyObject *py_csv_census(PyObject *self, PyObject *args) {
  (void)self;
  Py_buffer text;
  const char *want, *marks;
  Py_ssize_t want_len, n_marks;
  if (!PyArg_ParseTuple(args, "y*y#y#", &text, &want, &want_len, &marks, &n_marks)) {
    return NULL;
  }
  PyObject *result = NULL;
  if (want_len != 1) {
    PyErr_SetString(PyExc_ValueError, "count_byte: expected one byte");
  } else if (n_marks > IMU_CSV_CENSUS_MARKS) {
    PyErr_Format(PyExc_ValueError, "marks: at most %d bytes", IMU_CSV_CENSUS_MARKS);
  } else {
    size_t count = 0;
    unsigned found = 0;
    imu_status st;
    Py_BEGIN_ALLOW_THREADS st = imu_csv_census((const char *)text.buf, (size_t)text.len, want[0],
                                               marks, (size_t)n_marks, &count, &found);
    Py_END_ALLOW_THREADS if (st == IMU_OK) {
      result = Py_BuildValue("(nI)", (Py_ssize_t)count, found);
    }
    if (st != IMU_OK) {
      imu_py_status_error(st, "imu_csv_census");
    }
  }
  PyBuffer_Release(&text);
  return result;
}

static PyMethodDef csv_methods[] = {{"csv_numbers", (PyCFunction)(void (*)(void))py_csv_numbers,
                                     METH_VARARGS | METH_KEYWORDS, csv_numbers_doc},
                                    {"csv_census", py_csv_census, METH_VARARGS, csv_census_doc},
                                    {NULL, NULL, 0, NULL}};

int imu_py_add_csv(PyObject *module) { return PyModule_AddFunctions(module, csv_methods); }
