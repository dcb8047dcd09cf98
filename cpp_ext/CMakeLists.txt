# Two extension modules, each installed at the layer of its users (imports point downward):
#   hands._core     geometry kernels (capsule distances, convex-part distance and shift), used by all three layers;
#   retarget._core  the retarget layer's solvers (the mapping's sequence LM, validation's force closure).
set(HANDS_CORE_SOURCES src/module.cpp src/capsules.cpp src/convex_shift.cpp)
set(RETARGET_CORE_SOURCES src/retarget_module.cpp src/lm_solver.cpp src/force_closure.cpp)
nanobind_add_module(hands_core NB_STATIC ${HANDS_CORE_SOURCES})
nanobind_add_module(retarget_core NB_STATIC ${RETARGET_CORE_SOURCES})
foreach(target hands_core retarget_core)
  # both are called _core: each is built in a folder of its own
  set_target_properties(${target} PROPERTIES OUTPUT_NAME _core LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/${target})
  target_include_directories(${target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_link_libraries(${target} PRIVATE Eigen3::Eigen ${CMAKE_DL_LIBS})
  # No fused multiply-add contraction: the kernels must round exactly like their NumPy references
  # (hands/collision.py), which the tests compare to 1e-12 and whose branch choices must coincide.
  target_compile_options(${target} PRIVATE -O3 -Wall -Wextra -ffp-contract=off)
endforeach()
install(TARGETS hands_core LIBRARY DESTINATION hands)
install(TARGETS retarget_core LIBRARY DESTINATION retarget)
