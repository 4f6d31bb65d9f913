/* The CPython extension imulab._core: the module object only. The functions live in bind_*.c,
 * one file per C concept, and every one of them releases the GIL around its C call. */
#include "bind_common.h"

static struct PyModuleDef imu_module = {
    PyModuleDef_HEAD_INIT,
    "_core",
    "imulab's compiled core (csrc/): strict float64 buffers in, GIL released during C calls.",
    -1,
    NULL,
    NULL,
    NULL,
    NULL,
    NULL};

PyMODINIT_FUNC PyInit__core(void) {
  PyObject *m = PyModule_Create(&imu_module);
  if (m == NULL) {
    return NULL;
  }
  if (imu_py_add_allan(m) != 0 || imu_py_add_kf(m) != 0 || imu_py_add_ekf_thesis(m) != 0 ||
      imu_py_add_ahrs(m) != 0 || imu_py_add_csv(m) != 0) {
    Py_DECREF(m);
    return NULL;
  }
  return m;
}
