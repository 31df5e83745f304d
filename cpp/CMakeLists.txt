cmake_minimum_required(VERSION 3.18)
project(adaptarm_native LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

# Pinocchio, Eigen and urdfdom-headers come from the cmeel wheels (pin, cmeel-eigen,
# cmeel-urdfdom-headers) installed in the Python environment that builds this package.
find_package(Python 3.11 COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import cmeel, sys; sys.stdout.write(cmeel.__path__[0] + '/../cmeel.prefix')"
  OUTPUT_VARIABLE CMEEL_PREFIX)
if(NOT CMEEL_PREFIX)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c "import sysconfig, sys; sys.stdout.write(sysconfig.get_paths()['purelib'] + '/cmeel.prefix')"
    OUTPUT_VARIABLE CMEEL_PREFIX)
endif()
get_filename_component(CMEEL_PREFIX "${CMEEL_PREFIX}" ABSOLUTE)
list(APPEND CMAKE_PREFIX_PATH "${CMEEL_PREFIX}")
find_package(pinocchio REQUIRED)

# The C++ library: usable without Python.
add_library(adaptarm_core STATIC src/core.cpp src/csv.cpp)
target_include_directories(adaptarm_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(adaptarm_core PUBLIC pinocchio::pinocchio_default)
# Same rounding as NumPy: no fused multiply-add contraction.
target_compile_options(adaptarm_core PUBLIC -ffp-contract=off)
set_target_properties(adaptarm_core PROPERTIES INSTALL_RPATH "${CMEEL_PREFIX}/lib")

add_executable(egeland_example examples/egeland_example.cpp)
target_link_libraries(egeland_example PRIVATE adaptarm_core)
set_target_properties(egeland_example PROPERTIES INSTALL_RPATH "${CMEEL_PREFIX}/lib")

add_executable(alloc_test tests/alloc_test.cpp)
target_link_libraries(alloc_test PRIVATE adaptarm_core)
set_target_properties(alloc_test PROPERTIES INSTALL_RPATH "${CMEEL_PREFIX}/lib")

if(SKBUILD)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
    OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
  find_package(nanobind CONFIG REQUIRED)
  # NOMINSIZE: nanobind's default -Os makes Eigen code about 8x slower.
  nanobind_add_module(_core NOMINSIZE src/binding.cpp)
  target_link_libraries(_core PRIVATE adaptarm_core)
  set_target_properties(_core PROPERTIES INSTALL_RPATH "${CMEEL_PREFIX}/lib")
  install(TARGETS _core LIBRARY DESTINATION adaptarm_native)
  install(TARGETS alloc_test egeland_example RUNTIME DESTINATION adaptarm_native/bin)
endif()
