/* The resampling kernel as a CPython extension module, so that setuptools compiles kernel.c and
 * coverage.c into the wheel like any extension. The module itself is empty: native.py calls the
 * kernel's functions through ctypes on this module's file, as it does on the library a checkout
 * builds. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

static struct PyModuleDef kernel_module = {
    PyModuleDef_HEAD_INIT, "_kernel", "The resampling kernel (used through ctypes).", -1, NULL, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&kernel_module); }
