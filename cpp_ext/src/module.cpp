// Entry point of hands._core: the geometry kernels every layer uses (capsule distances of hand links,
// distances to and shifts out of convex parts). Each kernel lives in its own source file and registers itself
// through a bind_* function declared in include/retarget_core.hpp.
#include <nanobind/nanobind.h>
#include "retarget_core.hpp"

NB_MODULE(_core, m) {
    retarget_core::describe_module(
        m, "retarget C++ core, geometry: batched capsule and convex-part distances on NumPy arrays");
    retarget_core::bind_capsules(m);
    retarget_core::bind_convex_shift(m);
}
