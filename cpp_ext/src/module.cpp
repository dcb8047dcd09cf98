// Entry point of hands._core. Each kernel lives in its own source file and registers itself
// through a bind_* function declared in include/retarget_core.hpp.
#include <nanobind/nanobind.h>
#include "retarget_core.hpp"

namespace nb = nanobind;

NB_MODULE(_core, m) {
    m.doc() = "retarget C++ core: batched hot loops on NumPy arrays";
    m.attr("__version__") = "0.1.0";
    retarget_core::bind_all(m);
}
