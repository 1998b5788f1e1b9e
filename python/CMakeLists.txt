# The Python module `sparsecast` (docs/python.md): the C++ extension _sparsecast (python/src, a
# room above scene and app) and the package around it (python/sparsecast: __init__.py, the .pyi
# stubs, the napari reader and its npe2 manifest), assembled in ${CMAKE_BINARY_DIR}/python so that
# `PYTHONPATH=build/python python3 -c "import sparsecast"` works after tools/build.sh.

# Debian's python3-numpy, -dask and -pybind11 belong to the system interpreter: prefer it to a
# pyenv or virtualenv shim that happens to be first on PATH (-DPython_EXECUTABLE=... overrides).
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3)
endif()
find_package(Python 3.9 COMPONENTS Interpreter Development.Module)
if(Python_FOUND)
  set(PYBIND11_FINDPYTHON ON)
  find_package(pybind11 2.6 CONFIG QUIET)
endif()
if(NOT Python_FOUND OR NOT pybind11_FOUND)
  message(WARNING "the Python module is not built: needs python3-dev and pybind11-dev (tools/setup.sh); "
                  "-DSPARSECAST_PYTHON=OFF silences this")
  return()
endif()

set(SPARSECAST_PY_OUT ${CMAKE_BINARY_DIR}/python/sparsecast)
file(GLOB PY_BINDING_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
pybind11_add_module(_sparsecast MODULE ${PY_BINDING_SOURCES})
# The frame's float -> uint8 loop (render.cpp, quantize_channels) is written for the vectoriser,
# which GCC 12 runs fully only at -O3 (as src/maps' loops).
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/src/render.cpp PROPERTIES COMPILE_OPTIONS -O3)
target_link_libraries(_sparsecast PRIVATE sparsecast_app)
set_target_properties(_sparsecast PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${SPARSECAST_PY_OUT})

# The package's pure-Python files, copied beside the extension whenever they change.
file(GLOB PY_PACKAGE_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/sparsecast/*.py
     ${CMAKE_CURRENT_SOURCE_DIR}/sparsecast/*.pyi ${CMAKE_CURRENT_SOURCE_DIR}/sparsecast/*.yaml
     ${CMAKE_CURRENT_SOURCE_DIR}/sparsecast/py.typed)
set(PY_PACKAGE_COPIES)
foreach(f ${PY_PACKAGE_FILES})
  get_filename_component(name ${f} NAME)
  add_custom_command(OUTPUT ${SPARSECAST_PY_OUT}/${name}
                     COMMAND ${CMAKE_COMMAND} -E copy_if_different ${f} ${SPARSECAST_PY_OUT}/${name}
                     DEPENDS ${f} COMMENT "python: ${name}")
  list(APPEND PY_PACKAGE_COPIES ${SPARSECAST_PY_OUT}/${name})
endforeach()
# The distribution's metadata (dist-info): its entry point is how napari (npe2) finds napari.yaml.
set(SPARSECAST_DIST_INFO sparsecast-${PROJECT_VERSION}.dist-info)
file(GLOB PY_DIST_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/dist-info/*)
foreach(f ${PY_DIST_FILES})
  get_filename_component(name ${f} NAME)
  set(out ${CMAKE_BINARY_DIR}/python/${SPARSECAST_DIST_INFO}/${name})
  add_custom_command(OUTPUT ${out} COMMAND ${CMAKE_COMMAND} -E copy_if_different ${f} ${out} DEPENDS ${f}
                     COMMENT "python: ${SPARSECAST_DIST_INFO}/${name}")
  list(APPEND PY_PACKAGE_COPIES ${out})
endforeach()
add_custom_target(sparsecast_python ALL DEPENDS _sparsecast ${PY_PACKAGE_COPIES})

# `cmake --install build --prefix P` puts the package in P/lib/python3.X/dist-packages (Debian's
# site directory under a prefix: /usr/local is on python3's path as it is), no network needed.
set(SPARSECAST_PYTHON_INSTALL_DIR "lib/python${Python_VERSION_MAJOR}.${Python_VERSION_MINOR}/dist-packages"
    CACHE STRING "Where `cmake --install` puts the sparsecast package, relative to the prefix")
install(TARGETS _sparsecast LIBRARY DESTINATION ${SPARSECAST_PYTHON_INSTALL_DIR}/sparsecast)
install(FILES ${PY_PACKAGE_FILES} DESTINATION ${SPARSECAST_PYTHON_INSTALL_DIR}/sparsecast)
install(FILES ${PY_DIST_FILES} DESTINATION ${SPARSECAST_PYTHON_INSTALL_DIR}/${SPARSECAST_DIST_INFO})

# The pytest suite (python/tests), label `python`: tools/test.sh runs it through ctest once.
if(SPARSECAST_BUILD_TESTS)
  add_test(NAME python_tests
           COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/tests)
  set_tests_properties(python_tests PROPERTIES LABELS "python" TIMEOUT 300
                       ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;SPARSECAST_EXE=$<TARGET_FILE:sparsecast>;SPARSECAST_BUILD_DIR=${CMAKE_BINARY_DIR};SPARSECAST_CMAKE=${CMAKE_COMMAND}")
endif()
