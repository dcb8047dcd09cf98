// Entry point of retarget._core: the solvers of the retarget layer (the mapping's Levenberg-Marquardt over a
// sequence, the validation's batched force closure), installed beside their Python users.
#include <nanobind/nanobind.h>
#include "retarget_core.hpp"

NB_MODULE(_core, m) {
    retarget_core::describe_module(
        m, "retarget C++ core, solvers: sequence LM for the mapping, batched force closure for validation");
    retarget_core::bind_lm_solver(m);
    retarget_core::bind_force_closure(m);
}
