// Entry point of retarget._core: the solvers of the retarget layer (the mapping's Levenberg-Marquardt over a
// sequence, the validation's batched force closure), installed beside their Python users.
#include <nanobind/nanobind.h>
#include "retarget_core.hpp"

namespace nb = nanobind;

NB_MODULE(_core, m) {
    m.doc() = "retarget C++ core, solvers: sequence LM for the mapping, batched force closure for validation";
    m.attr("__version__") = "0.1.0";
    retarget_core::bind_lm_solver(m);
    retarget_core::bind_force_closure(m);
}
