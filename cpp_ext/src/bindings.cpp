#include "retarget_core.hpp"

namespace retarget_core {
void bind_all(nanobind::module_& m) { bind_capsules(m);
    bind_lm_solver(m);
    bind_convex_shift(m);
    { void bind_force_closure(nanobind::module_&); bind_force_closure(m); }  // src/force_closure.cpp
}
}
