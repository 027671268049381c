cmake_minimum_required(VERSION 3.22)
project(pdsc_native LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# Pinocchio, Eigen, urdfdom headers and Boost (Odeint) all live in the cmeel prefix of
# the Python environment (the `pin` wheel's libpinocchio, cmeel-eigen, cmeel-boost).
find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
                OUTPUT_VARIABLE CMEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE
                RESULT_VARIABLE cmeel_status)
if(NOT cmeel_status EQUAL 0 OR NOT CMEEL_PREFIX)
  message(FATAL_ERROR "pdsc: 'python -m cmeel cmake' failed: install the build requirements of pyproject.toml "
                      "(libpinocchio, cmeel-eigen, cmeel-urdfdom-headers, cmeel-boost) into this Python")
endif()
list(PREPEND CMAKE_PREFIX_PATH "${CMEEL_PREFIX}")
find_package(pinocchio 4.1 CONFIG REQUIRED)
find_package(Boost CONFIG REQUIRED COMPONENTS serialization)

execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE)
find_package(nanobind CONFIG REQUIRED)

nanobind_add_module(_native NB_STATIC
  src/pdsc/bindings/control.cpp
  src/pdsc/bindings/model.cpp
  src/pdsc/bindings/module.cpp
  src/pdsc/bindings/motion.cpp
  src/pdsc/bindings/sim.cpp
  src/pdsc/model/dynamics.cpp
  src/pdsc/model/kinematics.cpp
  src/pdsc/model/robot.cpp
  src/pdsc/motion/placement/checks.cpp
  src/pdsc/sim/closed_loop.cpp
  src/pdsc/sim/engine.cpp
  src/pdsc/sim/integrators/radau.cpp
  src/pdsc/sim/integrators/rosenbrock.cpp)
# src/pdsc/ mirrors the Python package path for path (src/pdsc/model/robot.cpp is the C++ of
# pdsc/model/robot.py); the files include each other by that path, "pdsc/model/robot.hpp".
target_include_directories(_native PRIVATE src)
target_link_libraries(_native PRIVATE pinocchio::pinocchio_default Boost::headers Boost::serialization)
target_compile_options(_native PRIVATE -O2)

# Installed as site-packages/pdsc/_native*.so; libpinocchio lives in
# site-packages/cmeel.prefix/lib, where pin's own modules find it.
set_target_properties(_native PROPERTIES INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib" BUILD_WITH_INSTALL_RPATH ON)
install(TARGETS _native LIBRARY DESTINATION pdsc)
