# The compiled closed loop, udetask._engine, built by scikit-build-core during `pip install`.
# Linked against the Pinocchio of the installed `pin` wheel (its CMake config lives under
# cmeel.prefix).  Without a C++ compiler, or with UDETASK_BUILD_ENGINE=0, nothing is built and
# udetask runs every simulation in its Python loop (one notice when it starts).
cmake_minimum_required(VERSION 3.18...3.31)
project(udetask LANGUAGES NONE)

if(DEFINED ENV{UDETASK_BUILD_ENGINE} AND "$ENV{UDETASK_BUILD_ENGINE}" STREQUAL "0")
  message(WARNING "udetask: UDETASK_BUILD_ENGINE=0, the compiled engine is not built; "
                  "simulations will use the Python loop")
  return()
endif()
include(CheckLanguage)
check_language(CXX)
if(NOT CMAKE_CXX_COMPILER)
  message(WARNING "udetask: no C++ compiler found, the compiled engine is not built; "
                  "simulations will use the Python loop (install g++ and reinstall for speed)")
  return()
endif()
enable_language(CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)
# every cmeel.prefix on the build interpreter's path (pin, eigen, boost, urdfdom headers)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
    "import os, sys; print(';'.join(os.path.join(p, 'cmeel.prefix') for p in sys.path if p and os.path.isdir(os.path.join(p, 'cmeel.prefix'))))"
  OUTPUT_VARIABLE UDETASK_CMEEL_PREFIXES OUTPUT_STRIP_TRAILING_WHITESPACE)
list(APPEND CMAKE_PREFIX_PATH ${UDETASK_CMEEL_PREFIXES})
execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE)
find_package(nanobind CONFIG REQUIRED)
find_package(pinocchio CONFIG REQUIRED)

nanobind_add_module(_engine NB_STATIC src/engine/module.cpp)
target_link_libraries(_engine PRIVATE pinocchio::pinocchio_default)
target_compile_options(_engine PRIVATE -O3)
# at run time the libraries come from the `pin` wheel installed beside udetask
set_target_properties(_engine PROPERTIES INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib"
                                         BUILD_WITH_INSTALL_RPATH ON)
install(TARGETS _engine LIBRARY DESTINATION udetask)
