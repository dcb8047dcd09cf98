# One extension module, hands._core, holding the hot loops. Every .cpp in src/ is part of it.
file(GLOB CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
nanobind_add_module(_core NB_STATIC ${CORE_SOURCES})
target_include_directories(_core PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(_core PRIVATE Eigen3::Eigen ${CMAKE_DL_LIBS})
# No fused multiply-add contraction: the kernels must round exactly like their NumPy references
# (hands/collision.py), which the tests compare to 1e-12 and whose branch choices must coincide.
target_compile_options(_core PRIVATE -O3 -Wall -Wextra -ffp-contract=off)
install(TARGETS _core LIBRARY DESTINATION hands)
