#include "retarget_core.hpp"

namespace retarget_core {
void bind_all(nanobind::module_& m) { (void)m; }
}
