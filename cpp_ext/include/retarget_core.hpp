#pragma once
#include <nanobind/nanobind.h>

namespace retarget_core {
// What both extension modules carry besides their kernels: a docstring and the package's version.
inline void describe_module(nanobind::module_& m, const char* doc) {
    m.doc() = doc;
    m.attr("__version__") = "0.1.0";
}

// One bind_* per kernel source file in src/.
// hands._core (src/module.cpp):
void bind_capsules(nanobind::module_& m);  // src/capsules.cpp
void bind_convex_shift(nanobind::module_& m);  // src/convex_shift.cpp
// retarget._core (src/retarget_module.cpp):
void bind_lm_solver(nanobind::module_& m);  // src/lm_solver.cpp
void bind_force_closure(nanobind::module_& m);  // src/force_closure.cpp
}
