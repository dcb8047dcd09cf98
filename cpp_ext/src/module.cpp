// Entry point of hands._core: the geometry kernels every layer uses (capsule distances of hand links,
// distances to and shifts out of convex parts). Each kernel lives in its own source file and registers itself
// through a bind_* function declared in include/retarget_core.hpp.
#include <nanobind/nanobind.h>
#include "retarget_core.hpp"

namespace nb = nanobind;

NB_MODULE(_core, m) {
    m.doc() = "retarget C++ core, geometry: batched capsule and convex-part distances on NumPy arrays";
    m.attr("__version__") = "0.1.0";
    retarget_core::bind_capsules(m);
    retarget_core::bind_convex_shift(m);
}
