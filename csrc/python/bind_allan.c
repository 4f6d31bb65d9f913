/* Binding for the allan functions of csrc/ (see include/imucore/allan.h). */
#include "bind_common.h"

#include <math.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

#include "imucore/allan.h"

/* Read the cluster sizes: a 1-d float64 array of integral values, or a list / tuple of Python
 * ints. Fills a PyMem_RawMalloc'd size_t array; returns -1 with an exception set. */
static int get_cluster_sizes(PyObject *obj, size_t **out_m, size_t *out_n) {
  *out_m = NULL;
  *out_n = 0;
  if (PyList_Check(obj) || PyTuple_Check(obj)) {
    Py_ssize_t len = PySequence_Fast_GET_SIZE(obj);
    if (len < 1) {
      PyErr_SetString(PyExc_ValueError, "m: expected at least one cluster size, got none");
      return -1;
    }
    size_t *m = PyMem_RawMalloc((size_t)len * sizeof(size_t));
    if (m == NULL) {
      PyErr_NoMemory();
      return -1;
    }
    for (Py_ssize_t i = 0; i < len; ++i) {
      PyObject *item = PySequence_Fast_GET_ITEM(obj, i);
      if (!PyLong_Check(item)) {
        PyErr_Format(PyExc_TypeError, "m[%zd]: expected an int, got %s", i, Py_TYPE(item)->tp_name);
        PyMem_RawFree(m);
        return -1;
      }
      long long v = PyLong_AsLongLong(item);
      if (v == -1 && PyErr_Occurred()) {
        PyMem_RawFree(m);
        return -1;
      }
      if (v < 1) {
        PyErr_Format(PyExc_ValueError, "m[%zd]: cluster sizes must be >= 1, got %lld", i, v);
        PyMem_RawFree(m);
        return -1;
      }
      m[i] = (size_t)v;
    }
    *out_m = m;
    *out_n = (size_t)len;
    return 0;
  }
  imu_py_array arr;
  if (imu_py_get_array(obj, "m", 1, 1, 0, &arr) != 0) {
    return -1;
  }
  if (arr.rows < 1) {
    PyErr_SetString(PyExc_ValueError, "m: expected at least one cluster size, got none");
    imu_py_release(&arr);
    return -1;
  }
  size_t *m = PyMem_RawMalloc(arr.rows * sizeof(size_t));
  if (m == NULL) {
    imu_py_release(&arr);
    PyErr_NoMemory();
    return -1;
  }
  for (size_t i = 0; i < arr.rows; ++i) {
    double v = arr.data[i];
    if (!(v >= 1.0) || v != floor(v) || v > 9.0e15) {
      PyObject *bad = PyFloat_FromDouble(v);
      PyErr_Format(PyExc_ValueError, "m[%zu]: expected an integer >= 1 (as float64), got %R", i,
                   bad);
      Py_XDECREF(bad);
      PyMem_RawFree(m);
      imu_py_release(&arr);
      return -1;
    }
    m[i] = (size_t)v;
  }
  imu_py_release(&arr);
  *out_m = m;
  *out_n = arr.rows;
  return 0;
}

/* 0 when every cluster size m (n_m,) is at most (n - 1) / 2 for n samples; else -1 with a
 * ValueError naming the first that is not. */
static int check_cluster_range(const size_t *m, size_t n_m, size_t n) {
  for (size_t j = 0; j < n_m; ++j) {
    if (m[j] > imu_allan_max_m(n)) {
      PyErr_Format(PyExc_ValueError, "m[%zu]: %zu exceeds (n - 1) / 2 = %zu for n = %zu", j, m[j],
                   imu_allan_max_m(n), n);
      return -1;
    }
  }
  return 0;
}

/* The C work of one call, run without the GIL: every column of the row-major (n, k) array y,
 * its phase into phase + c (n + 1) (or into work when phase is NULL), AVAR into avar (n_m, k),
 * the term counts into terms (n_m,) when not NULL. a_col (n_m) and t_col (n_m) are scratch. */
static imu_status run_columns(const double *y, size_t n, size_t k, const size_t *m, size_t n_m,
                              int blocked, double *phase, double *work, double *a_col,
                              size_t *t_col, double *avar, double *terms) {
  for (size_t c = 0; c < k; ++c) {
    double *x = phase != NULL ? phase + c * (n + 1) : work;
    imu_status st = imu_allan_overlapping(y + c, n, k, m, n_m, x, blocked, a_col, t_col);
    if (st != IMU_OK) {
      return st;
    }
    for (size_t j = 0; j < n_m; ++j) {
      avar[j * k + c] = a_col[j];
    }
  }
  if (terms != NULL) {
    for (size_t j = 0; j < n_m; ++j) {
      terms[j] = (double)t_col[j];
    }
  }
  return IMU_OK;
}

static PyObject *py_allan_overlapping(PyObject *self, PyObject *args, PyObject *kwargs) {
  static char *kwlist[] = {"y", "m", "out_avar", "out_terms", "blocked", "out_phase", NULL};
  PyObject *y_obj, *m_obj, *avar_obj, *terms_obj = Py_None, *phase_obj = Py_None;
  int blocked = 1;
  (void)self;
  if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OOO|OpO:allan_overlapping", kwlist, &y_obj,
                                   &m_obj, &avar_obj, &terms_obj, &blocked, &phase_obj)) {
    return NULL;
  }
  imu_py_array y, avar, terms, phase;
  terms.held = 0;
  phase.held = 0;
  size_t *m = NULL, n_m = 0;
  if (imu_py_get_array(y_obj, "y", 1, 2, 0, &y) != 0) {
    return NULL;
  }
  if (get_cluster_sizes(m_obj, &m, &n_m) != 0) {
    imu_py_release(&y);
    return NULL;
  }
  size_t n = y.rows, k = y.cols;
  if (imu_py_get_array(avar_obj, "out_avar", 1, 2, 1, &avar) != 0) {
    goto fail_m;
  }
  if (imu_py_check_shape(&avar, "out_avar", n_m, y.ndim == 1 ? 0 : k) != 0) {
    goto fail_avar;
  }
  if (terms_obj != Py_None) {
    if (imu_py_get_array(terms_obj, "out_terms", 1, 1, 1, &terms) != 0) {
      goto fail_avar;
    }
    if (imu_py_check_shape(&terms, "out_terms", n_m, 0) != 0) {
      goto fail_terms;
    }
  }
  if (phase_obj != Py_None) {
    if (imu_py_get_array(phase_obj, "out_phase", 2, 2, 1, &phase) != 0) {
      goto fail_terms;
    }
    if (imu_py_check_shape(&phase, "out_phase", k, n + 1) != 0) {
      goto fail_terms;
    }
  }
  if (n < 3) {
    PyErr_Format(PyExc_ValueError, "y: expected at least 3 samples, got %zu", n);
    goto fail_terms;
  }
  if (check_cluster_range(m, n_m, n) != 0) {
    goto fail_terms;
  }
  if (k < 1) {
    PyErr_SetString(PyExc_ValueError, "y: expected at least one column, got 0");
    goto fail_terms;
  }
  /* work: n + 1 phase points (unless out_phase holds them), then the n_m AVAR of one column */
  size_t n_work = (phase.held ? 0 : n + 1) + n_m;
  double *work = PyMem_RawMalloc(n_work * sizeof(double));
  size_t *t_col = PyMem_RawMalloc(n_m * sizeof(size_t));
  if (work == NULL || t_col == NULL) {
    PyMem_RawFree(work);
    PyMem_RawFree(t_col);
    PyErr_NoMemory();
    goto fail_terms;
  }
  double *a_col = work + (n_work - n_m);
  imu_status st;
  Py_BEGIN_ALLOW_THREADS;
  st = run_columns(y.data, n, k, m, n_m, blocked, phase.held ? phase.data : NULL, work, a_col,
                   t_col, avar.data, terms.held ? terms.data : NULL);
  Py_END_ALLOW_THREADS;
  PyMem_RawFree(work);
  PyMem_RawFree(t_col);
  if (st != IMU_OK) {
    if (st == IMU_ERR_NONFINITE) {
      PyErr_SetString(PyExc_ValueError, "y: contains NaN or infinite samples");
    } else {
      imu_py_status_error(st, "imu_allan_overlapping");
    }
    goto fail_terms;
  }
  imu_py_release(&phase);
  imu_py_release(&terms);
  imu_py_release(&avar);
  PyMem_RawFree(m);
  imu_py_release(&y);
  Py_RETURN_NONE;

fail_terms:
  imu_py_release(&phase);
  imu_py_release(&terms);
fail_avar:
  imu_py_release(&avar);
fail_m:
  PyMem_RawFree(m);
  imu_py_release(&y);
  return NULL;
}

/* --- out-of-core stream: the imu_allan_stream struct lives in a caller-owned float64 array --- */

#define STATE_WORDS ((sizeof(imu_allan_stream) + sizeof(double) - 1) / sizeof(double))

/* Copy the state out of its array after checking it still describes buffers of these sizes (so
 * no later call can read outside ring); -1 with an exception set. */
static int load_state(const imu_py_array *state, imu_allan_stream *st, size_t n_m,
                      const imu_py_array *ring, const imu_py_array *sums) {
  if (imu_py_check_shape(state, "state", STATE_WORDS, 0) != 0) {
    return -1;
  }
  memcpy(st, state->data, sizeof *st);
  size_t need = st->n >= 3 ? imu_allan_stream_ring_len(st->n, st->m_max) : 0;
  int ok = st->n >= 3 && st->n_m == n_m && st->m_max <= imu_allan_max_m(st->n) &&
           need == st->cap + IMU_ALLAN_SUM_BLOCK && st->wpos < st->cap && st->k0 <= st->max_terms &&
           st->max_terms <= st->n;
  if (!ok) {
    PyErr_SetString(PyExc_ValueError, "state: not a stream started by allan_stream_init with "
                                      "these cluster sizes");
    return -1;
  }
  if (ring != NULL && imu_py_check_shape(ring, "ring", need, 0) != 0) {
    return -1;
  }
  if (sums != NULL && imu_py_check_shape(sums, "sums", 2, n_m) != 0) {
    return -1;
  }
  return 0;
}

/* Cluster sizes of a running stream: each <= the stream's m_max. */
static int stream_m(PyObject *m_obj, const imu_allan_stream *st, size_t **m, size_t *n_m) {
  if (get_cluster_sizes(m_obj, m, n_m) != 0) {
    return -1;
  }
  for (size_t j = 0; j < *n_m; ++j) {
    if ((*m)[j] > st->m_max) {
      PyErr_Format(PyExc_ValueError, "m[%zu]: %zu is not one of the stream's cluster sizes", j,
                   (*m)[j]);
      PyMem_RawFree(*m);
      *m = NULL;
      return -1;
    }
  }
  return 0;
}

static PyObject *stream_status(imu_status st, const imu_allan_stream *s, const char *func) {
  if (st == IMU_ERR_NONFINITE) {
    PyErr_Format(PyExc_ValueError, "y: NaN or infinite sample at row %zu", s->bad_row);
    return NULL;
  }
  if (st == IMU_ERR_VALUE && s->phase == 0) {
    PyErr_Format(PyExc_ValueError, "y: a sample beyond %g or samples whose sum overflows",
                 IMU_ALLAN_MAX_ABS);
    return NULL;
  }
  return imu_py_status_error(st, func);
}

static PyObject *py_allan_stream_ring_len(PyObject *self, PyObject *args) {
  Py_ssize_t n, m_max;
  (void)self;
  if (!PyArg_ParseTuple(args, "nn:allan_stream_ring_len", &n, &m_max)) {
    return NULL;
  }
  if (n < 3 || m_max < 1 || (size_t)m_max > imu_allan_max_m((size_t)n)) {
    PyErr_Format(PyExc_ValueError, "m_max: %zd outside 1..(n - 1) / 2 for n = %zd", m_max, n);
    return NULL;
  }
  return PyLong_FromSize_t(imu_allan_stream_ring_len((size_t)n, (size_t)m_max));
}

static PyObject *py_allan_stream_init(PyObject *self, PyObject *args) {
  PyObject *state_obj, *m_obj, *ring_obj, *sums_obj;
  Py_ssize_t n;
  (void)self;
  if (!PyArg_ParseTuple(args, "OnOOO:allan_stream_init", &state_obj, &n, &m_obj, &ring_obj,
                        &sums_obj)) {
    return NULL;
  }
  imu_py_array state, ring, sums;
  size_t *m = NULL, n_m = 0;
  PyObject *ret = NULL;
  if (n < 3) {
    PyErr_Format(PyExc_ValueError, "n: expected at least 3 samples, got %zd", n);
    return NULL;
  }
  if (imu_py_get_array(state_obj, "state", 1, 1, 1, &state) != 0) {
    return NULL;
  }
  if (imu_py_get_array(ring_obj, "ring", 1, 1, 1, &ring) != 0) {
    goto out_state;
  }
  if (imu_py_get_array(sums_obj, "sums", 2, 2, 1, &sums) != 0) {
    goto out_ring;
  }
  if (get_cluster_sizes(m_obj, &m, &n_m) != 0) {
    goto out_sums;
  }
  if (imu_py_check_shape(&state, "state", STATE_WORDS, 0) != 0 ||
      imu_py_check_shape(&sums, "sums", 2, n_m) != 0) {
    goto out_m;
  }
  imu_allan_stream st;
  imu_status s =
      imu_allan_stream_init(&st, (size_t)n, m, n_m, ring.rows, sums.data, sums.data + n_m);
  if (s != IMU_OK) {
    PyErr_Format(PyExc_ValueError,
                 "allan_stream_init: cluster sizes outside 1..(n - 1) / 2 or a ring shorter "
                 "than allan_stream_ring_len (status %d)",
                 (int)s);
    goto out_m;
  }
  if (ring.rows != imu_allan_stream_ring_len((size_t)n, st.m_max)) {
    PyErr_SetString(PyExc_ValueError, "ring: expected exactly allan_stream_ring_len doubles");
    goto out_m;
  }
  memset(state.data, 0, STATE_WORDS * sizeof(double));
  memcpy(state.data, &st, sizeof st);
  ret = Py_None;
  Py_INCREF(ret);
out_m:
  PyMem_RawFree(m);
out_sums:
  imu_py_release(&sums);
out_ring:
  imu_py_release(&ring);
out_state:
  imu_py_release(&state);
  return ret;
}

static PyObject *py_allan_stream_mean(PyObject *self, PyObject *args) {
  PyObject *state_obj, *y_obj;
  (void)self;
  if (!PyArg_ParseTuple(args, "OO:allan_stream_mean", &state_obj, &y_obj)) {
    return NULL;
  }
  imu_py_array state, y;
  PyObject *ret = NULL;
  if (imu_py_get_array(state_obj, "state", 1, 1, 1, &state) != 0) {
    return NULL;
  }
  if (imu_py_get_array(y_obj, "y", 1, 1, 0, &y) != 0) {
    imu_py_release(&state);
    return NULL;
  }
  imu_allan_stream st;
  if (imu_py_check_shape(&state, "state", STATE_WORDS, 0) == 0) {
    memcpy(&st, state.data, sizeof st);
    if (st.n < 3 || st.seen1 > st.n) {
      PyErr_SetString(PyExc_ValueError, "state: not a stream started by allan_stream_init");
    } else {
      imu_status s;
      Py_BEGIN_ALLOW_THREADS;
      s = imu_allan_stream_mean(&st, y.data, y.rows, 1);
      Py_END_ALLOW_THREADS;
      if (s == IMU_OK) {
        memcpy(state.data, &st, sizeof st);
        ret = Py_None;
        Py_INCREF(ret);
      } else if (s == IMU_ERR_SIZE) {
        PyErr_Format(PyExc_ValueError, "y: %zu more samples than the stream's n = %zu",
                     st.seen1 + y.rows - st.n, st.n);
      } else {
        stream_status(s, &st, "imu_allan_stream_mean");
      }
    }
  }
  imu_py_release(&y);
  imu_py_release(&state);
  return ret;
}

static PyObject *py_allan_stream_begin_phase(PyObject *self, PyObject *args) {
  PyObject *state_obj, *ring_obj;
  (void)self;
  if (!PyArg_ParseTuple(args, "OO:allan_stream_begin_phase", &state_obj, &ring_obj)) {
    return NULL;
  }
  imu_py_array state, ring;
  PyObject *ret = NULL;
  if (imu_py_get_array(state_obj, "state", 1, 1, 1, &state) != 0) {
    return NULL;
  }
  if (imu_py_get_array(ring_obj, "ring", 1, 1, 1, &ring) != 0) {
    imu_py_release(&state);
    return NULL;
  }
  imu_allan_stream st;
  if (imu_py_check_shape(&state, "state", STATE_WORDS, 0) == 0) {
    memcpy(&st, state.data, sizeof st);
    if (load_state(&state, &st, st.n_m, &ring, NULL) == 0) {
      imu_status s = imu_allan_stream_begin_phase(&st, ring.data);
      if (s == IMU_OK) {
        memcpy(state.data, &st, sizeof st);
        ret = Py_None;
        Py_INCREF(ret);
      } else if (s == IMU_ERR_SIZE) {
        PyErr_Format(PyExc_ValueError, "allan_stream_begin_phase: %zu of %zu samples seen",
                     st.seen1, st.n);
      } else {
        stream_status(s, &st, "imu_allan_stream_begin_phase");
      }
    }
  }
  imu_py_release(&ring);
  imu_py_release(&state);
  return ret;
}

static PyObject *py_allan_stream_feed(PyObject *self, PyObject *args, PyObject *kwargs) {
  static char *kwlist[] = {"state", "m", "ring", "sums", "y", "out_x", NULL};
  PyObject *state_obj, *m_obj, *ring_obj, *sums_obj, *y_obj, *x_obj = Py_None;
  (void)self;
  if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OOOOO|O:allan_stream_feed", kwlist, &state_obj,
                                   &m_obj, &ring_obj, &sums_obj, &y_obj, &x_obj)) {
    return NULL;
  }
  imu_py_array state, ring, sums, y, x;
  state.held = ring.held = sums.held = y.held = x.held = 0;
  size_t *m = NULL, n_m = 0;
  PyObject *ret = NULL;
  imu_allan_stream st;
  if (imu_py_get_array(state_obj, "state", 1, 1, 1, &state) != 0 ||
      imu_py_get_array(ring_obj, "ring", 1, 1, 1, &ring) != 0 ||
      imu_py_get_array(sums_obj, "sums", 2, 2, 1, &sums) != 0 ||
      imu_py_get_array(y_obj, "y", 1, 1, 0, &y) != 0) {
    goto out;
  }
  if (x_obj != Py_None && (imu_py_get_array(x_obj, "out_x", 1, 1, 1, &x) != 0 ||
                           imu_py_check_shape(&x, "out_x", y.rows, 0) != 0)) {
    goto out;
  }
  if (imu_py_check_shape(&state, "state", STATE_WORDS, 0) != 0) {
    goto out;
  }
  memcpy(&st, state.data, sizeof st);
  if (stream_m(m_obj, &st, &m, &n_m) != 0 || load_state(&state, &st, n_m, &ring, &sums) != 0) {
    goto out;
  }
  if (y.rows > st.n - st.seen2) {
    PyErr_Format(PyExc_ValueError, "y: %zu more samples than the stream's n = %zu",
                 st.seen2 + y.rows - st.n, st.n);
    goto out;
  }
  imu_status s;
  Py_BEGIN_ALLOW_THREADS;
  s = imu_allan_stream_feed(&st, m, ring.data, sums.data, sums.data + n_m, y.data, y.rows, 1,
                            x.held ? x.data : NULL);
  Py_END_ALLOW_THREADS;
  if (s != IMU_OK) {
    imu_py_status_error(s, "imu_allan_stream_feed (call allan_stream_begin_phase first)");
    goto out;
  }
  memcpy(state.data, &st, sizeof st);
  ret = Py_None;
  Py_INCREF(ret);
out:
  PyMem_RawFree(m);
  imu_py_release(&x);
  imu_py_release(&y);
  imu_py_release(&sums);
  imu_py_release(&ring);
  imu_py_release(&state);
  return ret;
}

static PyObject *py_allan_stream_finish(PyObject *self, PyObject *args) {
  PyObject *state_obj, *m_obj, *sums_obj, *avar_obj, *terms_obj;
  (void)self;
  if (!PyArg_ParseTuple(args, "OOOOO:allan_stream_finish", &state_obj, &m_obj, &sums_obj, &avar_obj,
                        &terms_obj)) {
    return NULL;
  }
  imu_py_array state, sums, avar, terms;
  state.held = sums.held = avar.held = terms.held = 0;
  size_t *m = NULL, n_m = 0, *t = NULL;
  PyObject *ret = NULL;
  imu_allan_stream st;
  if (imu_py_get_array(state_obj, "state", 1, 1, 1, &state) != 0 ||
      imu_py_get_array(sums_obj, "sums", 2, 2, 1, &sums) != 0 ||
      imu_py_get_array(avar_obj, "out_avar", 1, 1, 1, &avar) != 0 ||
      imu_py_get_array(terms_obj, "out_terms", 1, 1, 1, &terms) != 0 ||
      imu_py_check_shape(&state, "state", STATE_WORDS, 0) != 0) {
    goto out;
  }
  memcpy(&st, state.data, sizeof st);
  if (stream_m(m_obj, &st, &m, &n_m) != 0 || load_state(&state, &st, n_m, NULL, &sums) != 0 ||
      imu_py_check_shape(&avar, "out_avar", n_m, 0) != 0 ||
      imu_py_check_shape(&terms, "out_terms", n_m, 0) != 0) {
    goto out;
  }
  t = PyMem_RawMalloc(n_m * sizeof(size_t));
  if (t == NULL) {
    PyErr_NoMemory();
    goto out;
  }
  imu_status s = imu_allan_stream_finish(&st, m, sums.data, sums.data + n_m, avar.data, t);
  if (s != IMU_OK) {
    PyErr_Format(PyExc_ValueError, "allan_stream_finish: %zu of %zu samples fed in pass 2",
                 st.seen2, st.n);
    goto out;
  }
  for (size_t j = 0; j < n_m; ++j) {
    terms.data[j] = (double)t[j];
  }
  memcpy(state.data, &st, sizeof st);
  ret = Py_None;
  Py_INCREF(ret);
out:
  PyMem_RawFree(t);
  PyMem_RawFree(m);
  imu_py_release(&terms);
  imu_py_release(&avar);
  imu_py_release(&sums);
  imu_py_release(&state);
  return ret;
}

/* --- noise identification and edf of every cluster size ---------------------------------- */

static PyObject *py_allan_noise_id(PyObject *self, PyObject *args, PyObject *kwargs) {
  static char *kwlist[] = {"x", "m", "out_alpha", "max_points", "min_points", "work", NULL};
  PyObject *x_obj, *m_obj, *out_obj, *work_obj = Py_None;
  Py_ssize_t max_points, min_points;
  (void)self;
  if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OOOnn|O:allan_noise_id", kwlist, &x_obj, &m_obj,
                                   &out_obj, &max_points, &min_points, &work_obj)) {
    return NULL;
  }
  if (min_points < 3 || max_points < min_points) {
    PyErr_SetString(PyExc_ValueError, "expected 3 <= min_points <= max_points");
    return NULL;
  }
  imu_py_array x, out, work_arr;
  x.held = out.held = work_arr.held = 0;
  size_t *m = NULL, n_m = 0, *next = NULL;
  int *alpha = NULL;
  double *work = NULL;
  PyObject *ret = NULL;
  if (imu_py_get_array(x_obj, "x", 1, 1, 0, &x) != 0 ||
      imu_py_get_array(out_obj, "out_alpha", 1, 1, 1, &out) != 0) {
    goto out;
  }
  if (get_cluster_sizes(m_obj, &m, &n_m) != 0 ||
      imu_py_check_shape(&out, "out_alpha", n_m, 0) != 0) {
    goto out;
  }
  /* scratch: the decimated points of a group of taus, at least max_points */
  size_t need = (size_t)max_points, have = need;
  if (work_obj != Py_None) {
    if (imu_py_get_array(work_obj, "work", 1, 1, 1, &work_arr) != 0) {
      goto out;
    }
    if (work_arr.rows < need) {
      PyErr_Format(PyExc_ValueError, "work: expected at least max_points = %zu doubles, got %zu",
                   need, work_arr.rows);
      goto out;
    }
    work = work_arr.data;
    have = work_arr.rows;
  } else {
    work = PyMem_RawMalloc(need * sizeof(double));
    if (work == NULL) {
      PyErr_NoMemory();
      goto out;
    }
  }
  next = PyMem_RawMalloc(n_m * sizeof(size_t));
  alpha = PyMem_RawMalloc(n_m * sizeof(int));
  if (next == NULL || alpha == NULL) {
    PyErr_NoMemory();
    goto out;
  }
  imu_status st;
  Py_BEGIN_ALLOW_THREADS;
  st = imu_allan_noise_id_all(x.data, x.rows, m, n_m, (size_t)max_points, (size_t)min_points, 2,
                              work, have, next, alpha);
  Py_END_ALLOW_THREADS;
  if (st != IMU_OK) {
    imu_py_status_error(st, "imu_allan_noise_id_all");
    goto out;
  }
  for (size_t j = 0; j < n_m; ++j) {
    out.data[j] = alpha[j] == IMU_ALLAN_ALPHA_NONE ? NAN : (double)alpha[j];
  }
  ret = Py_None;
  Py_INCREF(ret);
out:
  if (!work_arr.held) {
    PyMem_RawFree(work);
  }
  PyMem_RawFree(next);
  PyMem_RawFree(alpha);
  PyMem_RawFree(m);
  imu_py_release(&work_arr);
  imu_py_release(&out);
  imu_py_release(&x);
  return ret;
}

static int get_cursor(PyObject *obj, Py_buffer *view);

/* ValueError for a phase build's bad sample, or the status error; always NULL. */
static PyObject *phase_error(imu_status st) {
  if (st == IMU_ERR_NONFINITE || st == IMU_ERR_VALUE) {
    PyErr_SetString(PyExc_ValueError, "y: contains NaN, infinite or out-of-range samples");
  } else {
    imu_py_status_error(st, "imu_allan_phase");
  }
  return NULL;
}

/* y (n,) or (n, k) float64 with n >= 3 and column (-1: every column, allowed when every_ok)
 * checked; -1 with a Python error set otherwise. */
static int get_samples(PyObject *y_obj, Py_ssize_t column, int every_ok, imu_py_array *y) {
  if (imu_py_get_array(y_obj, "y", 1, 2, 0, y) != 0) {
    return -1;
  }
  if (y->rows < 3 || y->cols < 1) {
    PyErr_Format(PyExc_ValueError, "y: expected at least 3 samples and 1 column, got %zu x %zu",
                 y->rows, y->cols);
  } else if (column < (every_ok ? -1 : 0) || (column >= 0 && (size_t)column >= y->cols)) {
    PyErr_Format(PyExc_ValueError, "column: %zd is not a column of y (%zu columns)", column,
                 y->cols);
  } else {
    return 0;
  }
  imu_py_release(y);
  return -1;
}

/* allan_phase(y, out_phase, column=-1): the phase of every column of y (imu_allan_phase), or of
 * the one column given, into out_phase (k or 1, n + 1); GIL released. */
static PyObject *py_allan_phase(PyObject *self, PyObject *args, PyObject *kwargs) {
  static char *kwlist[] = {"y", "out_phase", "column", NULL};
  PyObject *y_obj, *phase_obj;
  Py_ssize_t column = -1;
  (void)self;
  if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OO|n:allan_phase", kwlist, &y_obj, &phase_obj,
                                   &column)) {
    return NULL;
  }
  imu_py_array y, phase;
  if (get_samples(y_obj, column, 1, &y) != 0) {
    return NULL;
  }
  size_t n = y.rows, k = y.cols;
  size_t c0 = column >= 0 ? (size_t)column : 0, c1 = column >= 0 ? c0 + 1 : k;
  PyObject *ret = NULL;
  phase.held = 0;
  if (imu_py_get_array(phase_obj, "out_phase", 2, 2, 1, &phase) != 0 ||
      imu_py_check_shape(&phase, "out_phase", c1 - c0, n + 1) != 0) {
    goto out;
  }
  imu_status st = IMU_OK;
  Py_BEGIN_ALLOW_THREADS;
  for (size_t c = c0; c < c1 && st == IMU_OK; ++c) {
    st = imu_allan_phase(y.data + c, n, k, phase.data + (c - c0) * (n + 1));
  }
  Py_END_ALLOW_THREADS;
  if (st != IMU_OK) {
    phase_error(st);
    goto out;
  }
  ret = Py_None;
  Py_INCREF(ret);
out:
  imu_py_release(&phase);
  imu_py_release(&y);
  return ret;
}

/* allan_phase_mean(y, column) -> float: pass 1 of the phase of one column (its checks and the
 * mean; imu_allan_phase_mean), GIL released. */
static PyObject *py_allan_phase_mean(PyObject *self, PyObject *args) {
  PyObject *y_obj;
  Py_ssize_t column;
  (void)self;
  if (!PyArg_ParseTuple(args, "On:allan_phase_mean", &y_obj, &column)) {
    return NULL;
  }
  imu_py_array y;
  if (get_samples(y_obj, column, 0, &y) != 0) {
    return NULL;
  }
  double mean = 0.0;
  imu_status st;
  Py_BEGIN_ALLOW_THREADS;
  st = imu_allan_phase_mean(y.data + column, y.rows, y.cols, &mean);
  Py_END_ALLOW_THREADS;
  imu_py_release(&y);
  return st != IMU_OK ? phase_error(st) : PyFloat_FromDouble(mean);
}

/* allan_phase_range(y, out_phase, column, mean, i0, i1, claim=None, done=None) -> bool: the
 * phase points X[i0 + 1 .. i1] of one column (and X[0] at i0 = 0) into out_phase (1, n + 1),
 * from the carry of [0, i0) (imu_allan_phase_carry) and the column's mean from
 * allan_phase_mean; with claim ((1,) int64), only if this call is the first to turn it from 0
 * to 1 (False: another thread claimed the range); done ((1,) int64) set to 1 once the points
 * are written (-1 on failure), before the GIL is taken back. GIL released. */
static PyObject *py_allan_phase_range(PyObject *self, PyObject *args, PyObject *kwargs) {
  static char *kwlist[] = {"y", "out_phase", "column", "mean", "i0", "i1", "claim", "done", NULL};
  PyObject *y_obj, *phase_obj, *claim_obj = Py_None, *done_obj = Py_None;
  Py_ssize_t column, i0, i1;
  double mean;
  (void)self;
  if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OOndnn|OO:allan_phase_range", kwlist, &y_obj,
                                   &phase_obj, &column, &mean, &i0, &i1, &claim_obj, &done_obj)) {
    return NULL;
  }
  imu_py_array y, phase;
  if (get_samples(y_obj, column, 0, &y) != 0) {
    return NULL;
  }
  size_t n = y.rows, k = y.cols;
  PyObject *ret = NULL;
  phase.held = 0;
  Py_buffer claim, done;
  claim.obj = NULL;
  done.obj = NULL;
  if (imu_py_get_array(phase_obj, "out_phase", 2, 2, 1, &phase) != 0 ||
      imu_py_check_shape(&phase, "out_phase", 1, n + 1) != 0 ||
      (done_obj != Py_None && get_cursor(done_obj, &done) != 0)) {
    goto out;
  }
  if (i0 < 0 || i1 < i0 || (size_t)i1 > n) {
    PyErr_Format(PyExc_ValueError, "range: [%zd, %zd) is not a range of %zu samples", i0, i1, n);
    goto out;
  }
  if ((size_t)i0 % IMU_ALLAN_PHASE_GROUP != 0 ||
      ((size_t)i1 != n && (size_t)i1 % IMU_ALLAN_PHASE_GROUP != 0)) {
    PyErr_Format(PyExc_ValueError,
                 "range: [%zd, %zd) must start on a multiple of %u samples and end on one or at "
                 "n = %zu",
                 i0, i1, (unsigned)IMU_ALLAN_PHASE_GROUP, n);
    goto out; /* before the claim: a refused range claims nothing */
  }
  if (claim_obj != Py_None) {
    if (get_cursor(claim_obj, &claim) != 0) {
      goto out;
    }
    int64_t expected = 0;
    if (!__atomic_compare_exchange_n((int64_t *)claim.buf, &expected, 1, 0, __ATOMIC_ACQ_REL,
                                     __ATOMIC_ACQUIRE)) {
      ret = Py_False; /* claimed by another thread */
      Py_INCREF(ret);
      goto out;
    }
  }
  const double *yc = y.data + column;
  double carry[2] = {0.0, 0.0};
  imu_status st;
  Py_BEGIN_ALLOW_THREADS;
  st = imu_allan_phase_carry(yc, n, k, mean, 0, (size_t)i0, carry);
  if (st == IMU_OK) {
    st = imu_allan_phase_range(yc, n, k, mean, (size_t)i0, (size_t)i1, carry, phase.data);
  }
  if (done.obj != NULL) { /* the points are written (or failed), before the GIL is taken back */
    __atomic_store_n((int64_t *)done.buf, st == IMU_OK ? 1 : -1, __ATOMIC_RELEASE);
  }
  Py_END_ALLOW_THREADS;
  if (st != IMU_OK) {
    phase_error(st);
    goto out;
  }
  ret = Py_True;
  Py_INCREF(ret);
out:
  if (claim.obj != NULL) {
    PyBuffer_Release(&claim);
  }
  if (done.obj != NULL) {
    PyBuffer_Release(&done);
  }
  imu_py_release(&phase);
  imu_py_release(&y);
  return ret;
}

/* allan_from_phase(x, m, out_avar, blocked=True): AVAR of the phase x (n + 1,) at the
 * cluster sizes m (imu_allan_from_phase[_blocked]), GIL released. */
static PyObject *py_allan_from_phase(PyObject *self, PyObject *args, PyObject *kwargs) {
  static char *kwlist[] = {"x", "m", "out_avar", "blocked", NULL};
  PyObject *x_obj, *m_obj, *avar_obj;
  int blocked = 1;
  (void)self;
  if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OOO|p:allan_from_phase", kwlist, &x_obj, &m_obj,
                                   &avar_obj, &blocked)) {
    return NULL;
  }
  imu_py_array x, avar;
  avar.held = 0;
  size_t *m = NULL, n_m = 0;
  PyObject *ret = NULL;
  if (imu_py_get_array(x_obj, "x", 1, 1, 0, &x) != 0) {
    return NULL;
  }
  if (get_cluster_sizes(m_obj, &m, &n_m) != 0 ||
      imu_py_get_array(avar_obj, "out_avar", 1, 1, 1, &avar) != 0 ||
      imu_py_check_shape(&avar, "out_avar", n_m, 0) != 0) {
    goto out;
  }
  if (x.rows < 4) {
    PyErr_Format(PyExc_ValueError, "x: expected at least 4 phase points, got %zu", x.rows);
    goto out;
  }
  size_t n = x.rows - 1;
  if (check_cluster_range(m, n_m, n) != 0) {
    goto out;
  }
  imu_status st;
  Py_BEGIN_ALLOW_THREADS;
  st = blocked ? imu_allan_from_phase_blocked(x.data, n, m, n_m, avar.data, NULL)
               : imu_allan_from_phase(x.data, n, m, n_m, avar.data, NULL);
  Py_END_ALLOW_THREADS;
  if (st != IMU_OK) {
    imu_py_status_error(st, "imu_allan_from_phase");
    goto out;
  }
  ret = Py_None;
  Py_INCREF(ret);
out:
  PyMem_RawFree(m);
  imu_py_release(&avar);
  imu_py_release(&x);
  return ret;
}

/* Cluster sizes claimed at a time by allan_from_phase_shared: four share the loads of x[k]. */
#define SHARED_GROUP 4u

/* Claim up to SHARED_GROUP of the n_m cluster sizes from the front (or the back, from_end) of
 * the unclaimed range packed in *cursor (front in the low 32 bits, back in the high 32): a
 * quarter of those left, rounded up (so the last claims are short and the two threads end
 * together), the count claimed (0 when none is left, or when the word no longer holds a range
 * within n_m), the first index in *j0. Lock-free: a compare-and-swap of the whole word, so two
 * threads never claim the same index. Any grouping gives the same bits. */
static size_t claim_sizes(int64_t *cursor, size_t n_m, int from_end, size_t *j0) {
  uint64_t old = (uint64_t)__atomic_load_n(cursor, __ATOMIC_ACQUIRE);
  for (;;) {
    size_t front = (size_t)(old & 0xffffffffu), back = (size_t)(old >> 32);
    if (front >= back || back > n_m) {
      return 0;
    }
    size_t quarter = (back - front + 3) / 4;
    size_t g = quarter < SHARED_GROUP ? quarter : SHARED_GROUP;
    size_t nf = from_end ? front : front + g, nb = from_end ? back - g : back;
    int64_t next = (int64_t)(((uint64_t)nb << 32) | (uint64_t)nf);
    if (__atomic_compare_exchange_n(cursor, (int64_t *)&old, next, 0, __ATOMIC_ACQ_REL,
                                    __ATOMIC_ACQUIRE)) {
      *j0 = from_end ? back - g : front;
      return g;
    }
  }
}

/* A writable, aligned, C-contiguous buffer of int64 into view: exactly one (one != 0: the
 * cursor of allan_from_phase_shared, or a flag) or at least one; -1 with the ValueError error
 * otherwise. */
static int get_words(PyObject *obj, Py_buffer *view, int one, const char *error) {
  if (PyObject_GetBuffer(obj, view, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) != 0) {
    return -1;
  }
  if (view->len < 8 || (one ? view->len != 8 : view->len % 8 != 0) || view->itemsize != 8 ||
      !imu_py_is_int64_format(view->format) || (uintptr_t)view->buf % 8 != 0) {
    PyErr_SetString(PyExc_ValueError, error);
    PyBuffer_Release(view);
    return -1;
  }
  return 0;
}

#define CURSOR_ERROR "cursor: expected a writable, aligned (1,) int64 array (8 bytes)"

static int get_cursor(PyObject *obj, Py_buffer *view) {
  return get_words(obj, view, 1, CURSOR_ERROR);
}

/* Polls of flag_wait between two sleeps once it has spun FLAG_SPINS times (~1 ms). */
#define FLAG_SPINS (1u << 16)

/* One spin of a busy wait: a hint to the core (and to a hypervisor) that this is one. */
static void cpu_relax(void) {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#elif defined(__aarch64__)
  __asm__ __volatile__("yield");
#endif
}

/* flag_wait(flag) -> int: wait, GIL released, until the int64 in flag ((1,) int64, as a cursor)
 * is nonzero, and return it: spinning for about a millisecond (a waiting helper starts within
 * a microsecond of flag_set instead of the ~0.1 to 0.2 ms of a wake-up from sleep on a VM),
 * then polling every 20 us. */
static PyObject *py_flag_wait(PyObject *self, PyObject *args) {
  PyObject *flag_obj;
  (void)self;
  if (!PyArg_ParseTuple(args, "O:flag_wait", &flag_obj)) {
    return NULL;
  }
  Py_buffer flag;
  if (get_cursor(flag_obj, &flag) != 0) {
    return NULL;
  }
  int64_t *word = flag.buf, v;
  Py_BEGIN_ALLOW_THREADS;
  for (size_t spins = 0; (v = __atomic_load_n(word, __ATOMIC_ACQUIRE)) == 0; ++spins) {
    if (spins < FLAG_SPINS) {
      cpu_relax();
    } else {
      struct timespec nap = {0, 20000};
      nanosleep(&nap, NULL);
    }
  }
  Py_END_ALLOW_THREADS;
  PyBuffer_Release(&flag);
  return PyLong_FromLongLong((long long)v);
}

/* Store value in every int64 of the object (one: exactly one, a flag) with release order
 * (what this thread wrote before is seen by a flag_wait that returns it). */
static PyObject *set_words(PyObject *args, const char *format, int one, const char *error) {
  PyObject *obj;
  long long value;
  if (!PyArg_ParseTuple(args, format, &obj, &value)) {
    return NULL;
  }
  Py_buffer words;
  if (get_words(obj, &words, one, error) != 0) {
    return NULL;
  }
  for (Py_ssize_t i = 0; i < words.len / 8; ++i) {
    __atomic_store_n((int64_t *)words.buf + i, (int64_t)value, __ATOMIC_RELEASE);
  }
  PyBuffer_Release(&words);
  Py_RETURN_NONE;
}

/* flag_set(flag, value): store value in the int64 of flag ((1,) int64, as a cursor). */
static PyObject *py_flag_set(PyObject *self, PyObject *args) {
  (void)self;
  return set_words(args, "OL:flag_set", 1, CURSOR_ERROR);
}

/* flag_set_all(flags, value): flag_set of every int64 of flags (a writable, aligned, 1-d
 * int64 array): one call, so an interrupt cannot leave some flags unset. */
static PyObject *py_flag_set_all(PyObject *self, PyObject *args) {
  (void)self;
  return set_words(args, "OL:flag_set_all", 0,
                   "flags: expected a writable, aligned 1-d int64 array");
}

/* allan_from_phase_shared(x, m, out_avar, cursor, from_end) -> int: allan_from_phase of the
 * cluster sizes this thread claims, four at a time, from the front (or the back) of the range
 * left in cursor, until none is left; GIL released. Two threads calling it with the same
 * cursor (initially n_m << 32) share the work of m between them, however fast each runs, and
 * write disjoint parts of out_avar: together the bits of one allan_from_phase call. Returns
 * how many cluster sizes this call summed. */
static PyObject *py_allan_from_phase_shared(PyObject *self, PyObject *args) {
  PyObject *x_obj, *m_obj, *avar_obj, *cursor_obj, *done_obj = Py_None;
  int from_end;
  (void)self;
  if (!PyArg_ParseTuple(args, "OOOOp|O:allan_from_phase_shared", &x_obj, &m_obj, &avar_obj,
                        &cursor_obj, &from_end, &done_obj)) {
    return NULL;
  }
  imu_py_array x, avar;
  avar.held = 0;
  Py_buffer cursor, done_flag;
  cursor.obj = NULL;
  done_flag.obj = NULL;
  size_t *m = NULL, n_m = 0, done = 0;
  PyObject *ret = NULL;
  if (imu_py_get_array(x_obj, "x", 1, 1, 0, &x) != 0) {
    return NULL;
  }
  if (get_cluster_sizes(m_obj, &m, &n_m) != 0 ||
      imu_py_get_array(avar_obj, "out_avar", 1, 1, 1, &avar) != 0 ||
      imu_py_check_shape(&avar, "out_avar", n_m, 0) != 0 || get_cursor(cursor_obj, &cursor) != 0 ||
      (done_obj != Py_None && get_cursor(done_obj, &done_flag) != 0)) {
    goto out;
  }
  if (x.rows < 4) {
    PyErr_Format(PyExc_ValueError, "x: expected at least 4 phase points, got %zu", x.rows);
    goto out;
  }
  size_t n = x.rows - 1;
  int64_t *word = cursor.buf;
  uint64_t start = (uint64_t)__atomic_load_n(word, __ATOMIC_ACQUIRE);
  if (check_cluster_range(m, n_m, n) != 0) {
    goto out;
  }
  if (n_m > 0xffffffffu) {
    PyErr_Format(PyExc_ValueError, "m: %zu cluster sizes, more than a cursor holds (2^32 - 1)",
                 n_m);
    goto out;
  }
  if (start == UINT64_MAX) { /* failed (flag_set_all(flags, -1)): nothing left to claim */
    ret = PyLong_FromSize_t(0);
    goto out;
  }
  if ((start >> 32) > n_m || (start & 0xffffffffu) > (start >> 32)) {
    PyErr_Format(PyExc_ValueError, "cursor: range %llu..%llu is not within the %zu cluster sizes",
                 (unsigned long long)(start & 0xffffffffu), (unsigned long long)(start >> 32), n_m);
    goto out;
  }
  imu_status st = IMU_OK;
  Py_BEGIN_ALLOW_THREADS;
  size_t j0, g;
  while (st == IMU_OK && (g = claim_sizes(word, n_m, from_end, &j0)) > 0) {
    st = imu_allan_from_phase_blocked(x.data, n, m + j0, g, avar.data + j0, NULL);
    done += g;
  }
  if (done_flag.obj != NULL) { /* this thread's sums are written (or failed) */
    __atomic_store_n((int64_t *)done_flag.buf, st == IMU_OK ? 1 : -1, __ATOMIC_RELEASE);
  }
  Py_END_ALLOW_THREADS;
  if (st != IMU_OK) {
    imu_py_status_error(st, "imu_allan_from_phase_blocked");
    goto out;
  }
  ret = PyLong_FromSize_t(done);
out:
  if (cursor.obj != NULL) {
    PyBuffer_Release(&cursor);
  }
  if (done_flag.obj != NULL) {
    PyBuffer_Release(&done_flag);
  }
  PyMem_RawFree(m);
  imu_py_release(&avar);
  imu_py_release(&x);
  return ret;
}

/* Grids of at most this many taus have their edf computed with the GIL held (about 1 us a tau,
 * less than a hand-over: released, a call of a two-thread Allan call would wait for the GIL
 * while the other thread runs Python, measured 50 us on 15 taus). */
#define EDF_GIL_KEPT 64u

static void edf_values(const imu_py_array *alpha, const size_t *m, size_t n_m, size_t n_phase,
                       imu_py_array *out) {
  for (size_t j = 0; j < n_m; ++j) {
    out->data[j] = imu_allan_edf((int)alpha->data[j], m[j], n_phase, 1);
  }
}

static PyObject *py_allan_edf(PyObject *self, PyObject *args) {
  PyObject *alpha_obj, *m_obj, *out_obj;
  Py_ssize_t n_phase;
  (void)self;
  if (!PyArg_ParseTuple(args, "OOnO:allan_edf", &alpha_obj, &m_obj, &n_phase, &out_obj)) {
    return NULL;
  }
  imu_py_array alpha, out;
  size_t *m = NULL, n_m = 0;
  PyObject *ret = NULL;
  if (imu_py_get_array(alpha_obj, "alpha", 1, 1, 0, &alpha) != 0) {
    return NULL;
  }
  if (imu_py_get_array(out_obj, "out_edf", 1, 1, 1, &out) != 0) {
    imu_py_release(&alpha);
    return NULL;
  }
  if (get_cluster_sizes(m_obj, &m, &n_m) != 0 || imu_py_check_shape(&alpha, "alpha", n_m, 0) != 0 ||
      imu_py_check_shape(&out, "out_edf", n_m, 0) != 0) {
    goto out;
  }
  for (size_t j = 0; j < n_m; ++j) {
    double a = alpha.data[j];
    if (!(a >= -2.0 && a <= 2.0) || a != floor(a) || n_phase < 4 ||
        m[j] > imu_allan_max_m((size_t)n_phase - 1)) {
      PyErr_Format(PyExc_ValueError,
                   "alpha[%zu] / m[%zu]: expected an integer alpha in -2..2 "
                   "and 1 <= m <= (n_phase - 2) / 2",
                   j, j);
      goto out;
    }
  }
  if (n_m <= EDF_GIL_KEPT) {
    edf_values(&alpha, m, n_m, (size_t)n_phase, &out);
  } else {
    Py_BEGIN_ALLOW_THREADS;
    edf_values(&alpha, m, n_m, (size_t)n_phase, &out);
    Py_END_ALLOW_THREADS;
  }
  ret = Py_None;
  Py_INCREF(ret);
out:
  PyMem_RawFree(m);
  imu_py_release(&out);
  imu_py_release(&alpha);
  return ret;
}

static PyMethodDef allan_methods[] = {
    {"allan_overlapping", (PyCFunction)(void (*)(void))py_allan_overlapping,
     METH_VARARGS | METH_KEYWORDS,
     "allan_overlapping(y, m, out_avar, out_terms=None, blocked=True, out_phase=None)\n\n"
     "Overlapping Allan variance of rate samples (imu_allan_overlapping).\n"
     "y: (n,) or (n, k) float64 C-contiguous, any unit; m: cluster sizes [samples], a 1-d\n"
     "float64 array of integers or a list of ints, each 1 <= m <= (n - 1) / 2;\n"
     "out_avar: (n_m,) or (n_m, k) float64, written with AVAR [unit of y squared];\n"
     "out_terms: (n_m,) float64 or None, written with n - 2m + 1; blocked: the cache-blocked\n"
     "variant (same bits); out_phase: (k, n + 1) float64 or None, written with the phase\n"
     "X_k = sum_{i<k} (y_i - mean) of each column [unit of y times samples].\n"
     "The GIL is released while C runs."},
    {"allan_phase", (PyCFunction)(void (*)(void))py_allan_phase, METH_VARARGS | METH_KEYWORDS,
     "allan_phase(y, out_phase, column=-1): the phase X_k = sum_{i<k} (y_i - mean) of every\n"
     "column of y (n,) or (n, k) float64 into out_phase (k, n + 1) float64 [unit of y times\n"
     "samples], or of column ``column`` only into out_phase (1, n + 1). ValueError on a NaN,\n"
     "inf or out-of-range sample. The GIL is released while C runs."},
    {"allan_phase_mean", py_allan_phase_mean, METH_VARARGS,
     "allan_phase_mean(y, column) -> float: the mean of one column of y and the checks of\n"
     "allan_phase (ValueError on a bad sample): step 1 of a phase built in ranges."},
    {"allan_phase_range", (PyCFunction)(void (*)(void))py_allan_phase_range,
     METH_VARARGS | METH_KEYWORDS,
     "allan_phase_range(y, out_phase, column, mean, i0, i1, claim=None, done=None) ->\n"
     "bool: the phase points X[i0 + 1 .. i1] of one column (X[0] too at i0 = 0) into\n"
     "out_phase (1, n + 1), from the mean of allan_phase_mean and the running total of\n"
     "[0, i0) (computed here, not read from out_phase: two threads may build two ranges at\n"
     "once); i0 a multiple of 1024,\n"
     "i1 too or n. Ranges covering [0, n) give the bits of allan_phase. With claim ((1,)\n"
     "int64) it builds only if it turns claim from 0 to 1 first (returns False otherwise);\n"
     "done ((1,) int64) is set to 1 once the points are written (-1 if the build failed),\n"
     "before the GIL is taken back. The GIL is released while C runs."},
    {"allan_from_phase", (PyCFunction)(void (*)(void))py_allan_from_phase,
     METH_VARARGS | METH_KEYWORDS,
     "allan_from_phase(x, m, out_avar, blocked=True): overlapping AVAR (n_m,) [unit of y\n"
     "squared] of one phase x (n + 1,) from allan_phase at the cluster sizes m (as for\n"
     "allan_overlapping; same bits for any subset of m). The GIL is released while C runs."},
    {"allan_from_phase_shared", py_allan_from_phase_shared, METH_VARARGS,
     "allan_from_phase_shared(x, m, out_avar, cursor, from_end, done=None) -> int:\n"
     "allan_from_phase of the cluster sizes this call claims, four at a time, from the front\n"
     "(or the back) of the range left in cursor ((1,) int64, front | back << 32; n_m << 32 at\n"
     "first), until none is left: two threads with one cursor share the sums of m, each\n"
     "writing its own part of out_avar; done ((1,) int64) is set to 1 once this call's sums\n"
     "are written (-1 if they failed), before the GIL is taken back. Returns how many cluster\n"
     "sizes it summed. The GIL is released while C runs."},
    {"flag_wait", py_flag_wait, METH_VARARGS,
     "flag_wait(flag) -> int: wait (GIL released, spinning ~1 ms, then polling every 20 us)\n"
     "until the int64 in flag ((1,) int64) is nonzero; returns it."},
    {"flag_set", py_flag_set, METH_VARARGS,
     "flag_set(flag, value): store value in flag's int64 (release order: what this thread\n"
     "wrote before is seen by the flag_wait that returns it)."},
    {"flag_set_all", py_flag_set_all, METH_VARARGS,
     "flag_set_all(flags, value): flag_set of every int64 of flags (1-d int64), in one call."},
    {"allan_stream_ring_len", py_allan_stream_ring_len, METH_VARARGS,
     "allan_stream_ring_len(n, m_max) -> int: doubles of ring a stream needs."},
    {"allan_stream_init", py_allan_stream_init, METH_VARARGS,
     "allan_stream_init(state, n, m, ring, sums): start an out-of-core stream over n samples.\n"
     "state: (ALLAN_STREAM_WORDS,) float64; ring: (allan_stream_ring_len(n, max(m)),) float64;\n"
     "sums: (2, n_m) float64. All caller-owned, passed unchanged to every later call."},
    {"allan_stream_mean", py_allan_stream_mean, METH_VARARGS,
     "allan_stream_mean(state, y): pass 1 over the next chunk y (1-d float64)."},
    {"allan_stream_begin_phase", py_allan_stream_begin_phase, METH_VARARGS,
     "allan_stream_begin_phase(state, ring): end pass 1 (ValueError on a NaN / inf sample)."},
    {"allan_stream_feed", (PyCFunction)(void (*)(void))py_allan_stream_feed,
     METH_VARARGS | METH_KEYWORDS,
     "allan_stream_feed(state, m, ring, sums, y, out_x=None): pass 2 over the next chunk y;\n"
     "out_x (len(y),) receives the phase X[i + 1] after each sample. GIL released."},
    {"allan_stream_finish", py_allan_stream_finish, METH_VARARGS,
     "allan_stream_finish(state, m, sums, out_avar, out_terms): AVAR (n_m,), terms (n_m,)."},
    {"allan_noise_id", (PyCFunction)(void (*)(void))py_allan_noise_id, METH_VARARGS | METH_KEYWORDS,
     "allan_noise_id(x, m, out_alpha, max_points, min_points, work=None): lag-1 ACF noise\n"
     "exponent of the phase x at every cluster size m into out_alpha (float64, NaN: too few\n"
     "points); work: optional float64 scratch of >= max_points doubles (more: larger groups of\n"
     "taus per sweep of x)."},
    {"allan_edf", py_allan_edf, METH_VARARGS,
     "allan_edf(alpha, m, n_phase, out_edf): Greenhall-Riley edf of the overlapping AVAR."},
    {NULL, NULL, 0, NULL}};

int imu_py_add_allan(PyObject *module) {
  if (PyModule_AddIntConstant(module, "ALLAN_STREAM_WORDS", (long)STATE_WORDS) != 0) {
    return -1;
  }
  return PyModule_AddFunctions(module, allan_methods);
}
