# The compiled closed loop, udetask._engine, built by scikit-build-core during `pip install`.
# Linked against the Pinocchio of the installed `pin` wheel (its CMake config lives under
# cmeel.prefix) and the Boost.Python of the same wheels (a pinocchio.Model crosses into the
# engine as that object).  udetask's closed loop is this engine: a C++ compiler is required,
# and without one the install stops, saying so.
#
# Reuse.  pip builds every install in a new isolated environment (/tmp/pip-build-env-XXXX), and
# scikit-build-core then clears CMakeCache.txt and CMakeFiles/ of the persistent build folder
# (every compiler path and include path moved), so the objects of the last install are gone and
# everything would compile again.  The linked engine is therefore kept in
# build/<wheel tag>/engine-cache/<key>/ with key.txt, the text of everything that determines
# the binary: the engine's sources and this file (their SHA-256), the compiler and linker and
# their versions, the flags and build type, the Python version and ABI, every distribution of
# the build environment (pin, the cmeel headers, nanobind, ...), the C library and the
# machine; <key> is the first 16 hex digits of its SHA-256.  When key.txt equals this build's
# text, that file is installed byte for byte instead of compiling; any difference compiles (a
# cache may only make the install faster, never change what it installs).  `rm -rf build`
# empties it.
cmake_minimum_required(VERSION 3.18...3.31)
project(udetask LANGUAGES NONE)

include(CheckLanguage)
check_language(CXX)
if(NOT CMAKE_CXX_COMPILER)
  # the engine is udetask's closed loop: there is no other, so no compiler, no install
  message(FATAL_ERROR "udetask: no C++ compiler found; udetask's closed loop is C++ "
                      "(src/engine): install one (apt-get install g++), then pip install again")
endif()
enable_language(CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)

# what the user sees (cmake/engine_build.py: on the terminal, since pip hides the build's
# output unless -v)
set(UDETASK_HELPER "${Python_EXECUTABLE}" "${CMAKE_CURRENT_SOURCE_DIR}/cmake/engine_build.py")
function(udetask_say)        # the build's first line; the arguments (no ';') are joined
  string(JOIN "" text ${ARGV})
  message(STATUS "udetask: ${text}")
  execute_process(COMMAND ${UDETASK_HELPER} say --first "${text}" OUTPUT_QUIET ERROR_QUIET)
endfunction()

# the cache key (see the top of this file)
set(UDETASK_ENGINE_OPTIONS -O3)
file(GLOB_RECURSE UDETASK_ENGINE_SOURCES RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}"
     CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/src/engine/*")
list(SORT UDETASK_ENGINE_SOURCES)
set(key "udetask engine cache key, version 1\n")
foreach(file IN LISTS UDETASK_ENGINE_SOURCES ITEMS CMakeLists.txt cmake/engine_build.py)
  file(SHA256 "${CMAKE_CURRENT_SOURCE_DIR}/${file}" digest)
  string(APPEND key "file ${file} ${digest}\n")
  # an edited source configures again (a new key) before a build outside pip compiles it
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${file}")
endforeach()
execute_process(COMMAND "${CMAKE_CXX_COMPILER}" --version OUTPUT_VARIABLE compiler_version
                ERROR_QUIET OUTPUT_STRIP_TRAILING_WHITESPACE)
execute_process(COMMAND "${CMAKE_LINKER}" --version OUTPUT_VARIABLE linker_version
                ERROR_QUIET OUTPUT_STRIP_TRAILING_WHITESPACE)
string(TOUPPER "${CMAKE_BUILD_TYPE}" config)
string(APPEND key
  "compiler ${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION} ${CMAKE_CXX_COMPILER}\n"
  "compiler --version ${compiler_version}\n"
  "linker ${CMAKE_LINKER} ${linker_version}\n"
  "strip ${CMAKE_STRIP}\n"
  "build type ${CMAKE_BUILD_TYPE}\n"
  "cxx flags ${CMAKE_CXX_FLAGS} | ${CMAKE_CXX_FLAGS_${config}} | ${UDETASK_ENGINE_OPTIONS}\n"
  "module linker flags ${CMAKE_MODULE_LINKER_FLAGS} | ${CMAKE_MODULE_LINKER_FLAGS_${config}}\n"
  "shared linker flags ${CMAKE_SHARED_LINKER_FLAGS} | ${CMAKE_SHARED_LINKER_FLAGS_${config}}\n"
  "python ${Python_VERSION} ${Python_SOABI} ${Python_INCLUDE_DIRS}\n")
execute_process(COMMAND ${UDETASK_HELPER} environment OUTPUT_VARIABLE build_environment
                RESULT_VARIABLE status OUTPUT_STRIP_TRAILING_WHITESPACE)
if(NOT status EQUAL 0)
  message(FATAL_ERROR "udetask: cmake/engine_build.py environment failed (${status})")
endif()
string(APPEND key "${build_environment}\n")
# the folder is named by the key's first 16 hex digits; its key.txt must equal the whole key
string(SHA256 digest "${key}")
string(SUBSTRING "${digest}" 0 16 UDETASK_ENGINE_KEY)
set(UDETASK_ENGINE_CACHE "${CMAKE_BINARY_DIR}/engine-cache/${UDETASK_ENGINE_KEY}")
file(WRITE "${CMAKE_BINARY_DIR}/engine-key.txt" "${key}")
file(RELATIVE_PATH shown_cache "${CMAKE_CURRENT_SOURCE_DIR}" "${UDETASK_ENGINE_CACHE}")
set(cached "")
if(EXISTS "${UDETASK_ENGINE_CACHE}/key.txt")
  file(READ "${UDETASK_ENGINE_CACHE}/key.txt" stored_key)
  if(stored_key STREQUAL key)
    file(GLOB cached "${UDETASK_ENGINE_CACHE}/_engine*")
  endif()
endif()
if(cached)
  # the same inputs were compiled before: install that binary as install(TARGETS) would have
  # (file(INSTALL TYPE MODULE), then strip when the install strips)
  udetask_say("the compiled engine is reused from ${shown_cache} (same sources, "
              "compiler, flags, Python and Pinocchio as a previous install): nothing to compile")
  get_filename_component(name "${cached}" NAME)
  install(CODE "
    file(INSTALL DESTINATION \"\${CMAKE_INSTALL_PREFIX}/udetask\" TYPE MODULE FILES \"${cached}\")
    if(CMAKE_INSTALL_DO_STRIP AND NOT \"${CMAKE_STRIP}\" STREQUAL \"\")
      execute_process(COMMAND \"${CMAKE_STRIP}\"
                      \"\$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/udetask/${name}\")
    endif()")
  return()
endif()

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
# Boost.Python of the cmeel-boost wheel pin depends on: the engine reads the pinocchio.Model
# objects of Pinocchio's own bindings (BoostConfig's variant detection refuses the wheel's
# library, so it is found by name)
find_library(UDETASK_BOOST_PYTHON
             NAMES boost_python${Python_VERSION_MAJOR}${Python_VERSION_MINOR}
             PATHS ${UDETASK_CMEEL_PREFIXES} PATH_SUFFIXES lib NO_DEFAULT_PATH REQUIRED)

nanobind_add_module(_engine NB_STATIC src/engine/module.cpp)
target_link_libraries(_engine PRIVATE pinocchio::pinocchio_default ${UDETASK_BOOST_PYTHON})
target_compile_options(_engine PRIVATE ${UDETASK_ENGINE_OPTIONS})
# at run time the libraries come from the `pin` wheel installed beside udetask
set_target_properties(_engine PROPERTIES INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib"
                                         BUILD_WITH_INSTALL_RPATH ON)
install(TARGETS _engine LIBRARY DESTINATION udetask)

# a line per compiled file, then the build's time, and the engine kept under its key
set_target_properties(_engine nanobind-static PROPERTIES
                      CXX_COMPILER_LAUNCHER "${UDETASK_HELPER};compile;--")
string(TIMESTAMP started "%s")
add_custom_command(TARGET _engine POST_BUILD VERBATIM
  COMMAND ${UDETASK_HELPER} store "$<TARGET_FILE:_engine>" "${CMAKE_BINARY_DIR}/engine-key.txt"
          "${UDETASK_ENGINE_CACHE}" "${shown_cache}" "${started}")
udetask_say("compiling the C++ engine, once: several minutes, a line per file (pip itself "
            "shows only its spinner meanwhile)")
