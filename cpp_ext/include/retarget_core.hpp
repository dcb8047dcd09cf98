#pragma once
#include <nanobind/nanobind.h>

namespace retarget_core {
// Registers every kernel on the module; defined in bindings.cpp.
void bind_all(nanobind::module_& m);

// One bind_* per kernel source file in src/.
void bind_capsules(nanobind::module_& m);  // src/capsules.cpp
void bind_lm_solver(nanobind::module_& m);  // src/lm_solver.cpp
void bind_convex_shift(nanobind::module_& m);  // src/convex_shift.cpp
}
