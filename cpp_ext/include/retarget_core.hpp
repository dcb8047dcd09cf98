#pragma once
#include <nanobind/nanobind.h>

namespace retarget_core {
// Registers every kernel on the module; defined in bindings.cpp.
void bind_all(nanobind::module_& m);
}
