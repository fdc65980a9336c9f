/* Compiled scalar kernels of the model's hot arithmetic (wmr_kernels.c), offered to the Python
 * slaves as the module ``_wmr_kernels`` (in sys.modules before a slave is imported). */
#ifndef WMR_KERNELS_H
#define WMR_KERNELS_H

#include "wmr_fmi_common.h"

/* The module object (a new reference), made once per loaded binary; NULL (error cleared) when this
   Python lacks the C API it needs or sin/cos cannot be found. Exported for the tests (ctypes):
   the caller holds the GIL. */
__attribute__((visibility("default"))) PyObject *wmr_kernels_module(void);

#pragma GCC visibility push(hidden)
/* Put the module into sys.modules as "_wmr_kernels" unless it is there; under the GIL, py ready.
   Never fails (without the module the slaves run their Python arithmetic). */
void wmr_kernels_install(void);
#pragma GCC visibility pop

#endif
