cmake_minimum_required(VERSION 3.22)
project(sparsecast VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(SPARSECAST_BUILD_TESTS "Build the GoogleTest suite" ON)
option(SPARSECAST_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(SPARSECAST_FUZZ "Build the libFuzzer targets (needs clang); with SPARSECAST_BUILD_TESTS the unit tests too, on the same sanitized libraries" OFF)
option(SPARSECAST_MPI "Build with MPI (mpirun -np N sparsecast convert/export) where OpenMPI is found" ON)
option(SPARSECAST_PYTHON "Build the Python module (python/: import sparsecast) where python3-dev and pybind11 are found" ON)

# -Wno-missing-field-initializers: the Vulkan idiom `VkFooCreateInfo info{VK_STRUCTURE_TYPE_FOO}`
# value-initialises (zeroes) every other member on purpose.
add_compile_options(-Wall -Wextra -Wpedantic -Wno-missing-field-initializers)
if(SPARSECAST_PYTHON AND NOT SPARSECAST_FUZZ)
  # The static libraries are linked into the Python extension (a shared object) too, so they are
  # position-independent. -fno-semantic-interposition keeps what -fPIC would otherwise cost GCC
  # (calls to our own global functions stay inlinable: nothing here is meant to be interposed);
  # docs/benchmarks.md measures the renderer and the converter with and without it.
  set(CMAKE_POSITION_INDEPENDENT_CODE ON)
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    add_compile_options(-fno-semantic-interposition)
  endif()
endif()
if(SPARSECAST_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
if(SPARSECAST_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Vulkan REQUIRED)
find_package(PkgConfig REQUIRED)
find_package(PNG REQUIRED)
find_package(TBB REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(fmt REQUIRED)
find_package(ZLIB REQUIRED)
find_package(TIFF REQUIRED)
find_package(pugixml REQUIRED)  # the OME-XML of OME-TIFF descriptions
# OpenVDB: Debian's FindOpenVDB.cmake insists on Boost headers the library does not need here,
# so the shared library and its Imath headers are found directly.
find_library(OPENVDB_LIBRARY openvdb REQUIRED)
find_path(OPENVDB_INCLUDE_DIR openvdb/openvdb.h REQUIRED)
pkg_check_modules(IMATH REQUIRED IMPORTED_TARGET Imath)
add_library(sparsecast_openvdb INTERFACE)
target_include_directories(sparsecast_openvdb INTERFACE ${OPENVDB_INCLUDE_DIR})
target_link_libraries(sparsecast_openvdb INTERFACE ${OPENVDB_LIBRARY} PkgConfig::IMATH TBB::tbb)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(BLOSC REQUIRED IMPORTED_TARGET blosc)   # Zarr v2's usual chunk codec
pkg_check_modules(ISAL REQUIRED IMPORTED_TARGET libisal)  # CRC-32C of Zarr v3 shard indexes
find_program(GLSLANG_VALIDATOR glslangValidator REQUIRED)

# --- Shaders: GLSL -> SPIR-V embedded as uint32_t arrays in generated headers. ---
set(SHADER_DIR ${CMAKE_CURRENT_SOURCE_DIR}/shaders)
set(SHADER_OUT ${CMAKE_CURRENT_BINARY_DIR}/shaders)
file(MAKE_DIRECTORY ${SHADER_OUT})
file(GLOB SHADER_SOURCES CONFIGURE_DEPENDS ${SHADER_DIR}/*.comp)
file(GLOB SHADER_HEADERS CONFIGURE_DEPENDS ${SHADER_DIR}/*.h ${SHADER_DIR}/*.glsl)
set(SPIRV_HEADERS)
foreach(src ${SHADER_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  set(out ${SHADER_OUT}/${name}_spv.h)
  add_custom_command(
    OUTPUT ${out}
    COMMAND ${GLSLANG_VALIDATOR} -V --target-env vulkan1.2 -I${SHADER_DIR}
            --vn ${name}_spv -o ${out} ${src}
    DEPENDS ${src} ${SHADER_HEADERS}
    COMMENT "glslang: ${name}.comp -> SPIR-V")
  list(APPEND SPIRV_HEADERS ${out})
endforeach()
# The ray caster once more without the effects' code at all: the baseline against which
# `sparsecast sweep` shows that a scene without effects does not pay for their existence.
set(out ${SHADER_OUT}/raycast_noeffects_spv.h)
add_custom_command(
  OUTPUT ${out}
  COMMAND ${GLSLANG_VALIDATOR} -V --target-env vulkan1.2 -I${SHADER_DIR} -DSPARSECAST_NO_EFFECTS
          --vn raycast_noeffects_spv -o ${out} ${SHADER_DIR}/raycast.comp
  DEPENDS ${SHADER_DIR}/raycast.comp ${SHADER_HEADERS}
  COMMENT "glslang: raycast.comp (no effects) -> SPIR-V")
list(APPEND SPIRV_HEADERS ${out})
add_custom_target(sparsecast_shaders DEPENDS ${SPIRV_HEADERS})

# --- Libraries, one per room (see docs/architecture.md). ---
# Three rooms in one library: util (errors, atomic outputs, bounded JSON, huge pages), core (the
# data model) and maps (block grids, value ranges, distance and cell maps, residency).
file(GLOB CORE_SOURCES CONFIGURE_DEPENDS src/util/*.cpp src/core/*.cpp src/maps/*.cpp)
add_library(sparsecast_core STATIC ${CORE_SOURCES})
# The host distance transform's row loops are written for the vectoriser, which GCC 12 runs
# fully only at -O3 (RelWithDebInfo is -O2: 3.5x slower there); so are the block ranges' passes.
set_source_files_properties(src/maps/distance_map.cpp src/maps/cell_map.cpp src/maps/block_grid.cpp PROPERTIES COMPILE_OPTIONS "-O3")
# core/synth.cpp: its row loops vectorised (and cloned for AVX2 / AVX-512); no FMA contraction, so
# that every CPU and clone computes the same bits (issue 31 item 4); -fno-trapping-math (no value
# changes, only FP exceptions not kept) lets it turn the clamps and selects into blends.
set_source_files_properties(src/core/synth.cpp PROPERTIES COMPILE_OPTIONS "-O3;-ffp-contract=off;-fno-trapping-math")
target_include_directories(sparsecast_core PUBLIC src ${SHADER_DIR})
target_link_libraries(sparsecast_core PUBLIC PNG::PNG nlohmann_json::nlohmann_json fmt::fmt TBB::tbb)
# MPI (docs/mpi.md): `mpirun -np N sparsecast convert|export` where OpenMPI is found. The same
# binary started without mpirun never initialises MPI (util/mpi.cpp).
if(SPARSECAST_MPI AND NOT SPARSECAST_FUZZ)
  # The C API only (the project enables C++ alone; OpenMPI's C++ bindings are not needed).
  set(MPI_CXX_SKIP_MPICXX ON)
  find_package(MPI COMPONENTS CXX)
endif()
if(MPI_CXX_FOUND)
  target_link_libraries(sparsecast_core PRIVATE MPI::MPI_CXX)
  set_source_files_properties(src/util/mpi.cpp PROPERTIES COMPILE_DEFINITIONS SPARSECAST_HAVE_MPI=1)
  set(SPARSECAST_HAVE_MPI ON)
else()
  set(SPARSECAST_HAVE_MPI OFF)
endif()

# NIfTI (nifti_source.cpp) needs only zlib: its two fixed headers are decoded there, not by
# libnifti2, which allocates header extensions from hostile sizes and is not fuzzed with our
# sanitizers (see that file).
# Optional parts in modules of their own (util/module_loader: dlopen on first use): where a build
# tree and an installed tree keep them.
include(GNUInstallDirs)
set_source_files_properties(src/util/module_loader.cpp PROPERTIES COMPILE_DEFINITIONS
  "SPARSECAST_MODULE_BUILD_DIR=\"${CMAKE_BINARY_DIR}\";SPARSECAST_MODULE_INSTALL_DIR=\"${CMAKE_INSTALL_FULL_LIBDIR}/sparsecast\"")
target_link_libraries(sparsecast_core PRIVATE ${CMAKE_DL_LIBS})

# libcurl: Zarr stores read from http:// and https:// URLs, in the module libsparsecast_curl.so
# (io/curl/curl_transport.cpp; io/curl_module.hpp): linked into the program, libcurl's ~25 shared
# objects were loaded at every command's start.
find_package(CURL REQUIRED)
file(GLOB IO_SOURCES CONFIGURE_DEPENDS src/io/*.cpp)
add_library(sparsecast_io STATIC ${IO_SOURCES})
target_link_libraries(sparsecast_io PUBLIC sparsecast_core PkgConfig::ZSTD ZLIB::ZLIB TIFF::TIFF sparsecast_openvdb)
target_link_libraries(sparsecast_io PRIVATE pugixml::pugixml PkgConfig::BLOSC PkgConfig::ISAL)
add_library(sparsecast_curl MODULE src/io/curl/curl_transport.cpp)
target_include_directories(sparsecast_curl PRIVATE src)
target_link_libraries(sparsecast_curl PRIVATE CURL::libcurl)
set_target_properties(sparsecast_curl PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR} CXX_VISIBILITY_PRESET hidden)
install(TARGETS sparsecast_curl LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}/sparsecast)
add_dependencies(sparsecast_io sparsecast_curl)
# Movies (io/video_writer, issue 33): H.264 and VP9 through Debian's FFmpeg libraries. Without
# them the build still works; `movie` then writes PNG sequences only and says why for MP4/WebM.
option(SPARSECAST_WITH_FFMPEG "Write MP4/WebM movies with FFmpeg when it is found (OFF: PNG sequences only)" ON)
if(SPARSECAST_WITH_FFMPEG)
  pkg_check_modules(FFMPEG IMPORTED_TARGET libavcodec libavformat libswscale libavutil)
endif()
if(SPARSECAST_WITH_FFMPEG AND FFMPEG_FOUND)
  # FFmpeg lives in a module of its own, loaded by io/video_writer only when a movie is written
  # (io/video_encoder_abi.h): linked into the program it loaded ~110 shared objects at every start.
  add_library(sparsecast_ffmpeg MODULE src/io/ffmpeg/video_encoder.cpp)
  target_include_directories(sparsecast_ffmpeg PRIVATE src)
  target_link_libraries(sparsecast_ffmpeg PRIVATE PkgConfig::FFMPEG)
  set_target_properties(sparsecast_ffmpeg PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}
                                                     CXX_VISIBILITY_PRESET hidden)
  install(TARGETS sparsecast_ffmpeg LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}/sparsecast)
  add_dependencies(sparsecast_io sparsecast_ffmpeg)
  set_source_files_properties(src/io/video_writer.cpp PROPERTIES COMPILE_DEFINITIONS SPARSECAST_HAVE_FFMPEG=1)
else()
  message(WARNING "sparsecast movie writes PNG sequences only: MP4/WebM need libavcodec-dev, libavformat-dev, libswscale-dev (tools/setup.sh)")
  set_source_files_properties(src/io/video_writer.cpp PROPERTIES COMPILE_DEFINITIONS SPARSECAST_HAVE_FFMPEG=0)
endif()

file(GLOB CONVERT_SOURCES CONFIGURE_DEPENDS src/convert/*.cpp)
add_library(sparsecast_convert STATIC ${CONVERT_SOURCES})
target_link_libraries(sparsecast_convert PUBLIC sparsecast_io)
# The converter's per-voxel loops (min/max, summaries, downsampling) need the vectoriser: every
# file of convert_to_scv (all of src/convert but zarr_writer.cpp).
set_source_files_properties(src/convert/brick_converter.cpp src/convert/level_builder.cpp src/convert/level_bricks.cpp
                            src/convert/level_summaries.cpp src/convert/downsample.cpp PROPERTIES COMPILE_OPTIONS -O3)
# io/scv_format.cpp: the check of every summary pair read (decode_summary_pairs) vectorised.
set_source_files_properties(src/io/scv_format.cpp PROPERTIES COMPILE_OPTIONS -O3)

file(GLOB GPU_SOURCES CONFIGURE_DEPENDS src/gpu/*.cpp)
add_library(sparsecast_gpu STATIC ${GPU_SOURCES})
target_link_libraries(sparsecast_gpu PUBLIC sparsecast_core Vulkan::Vulkan)

file(GLOB REFERENCE_SOURCES CONFIGURE_DEPENDS src/reference/*.cpp)
add_library(sparsecast_reference STATIC ${REFERENCE_SOURCES})
target_link_libraries(sparsecast_reference PUBLIC sparsecast_core)

file(GLOB RENDER_SOURCES CONFIGURE_DEPENDS src/render/*.cpp)
add_library(sparsecast_render STATIC ${RENDER_SOURCES})
add_dependencies(sparsecast_render sparsecast_shaders)
target_include_directories(sparsecast_render PUBLIC ${SHADER_OUT})
target_link_libraries(sparsecast_render PUBLIC sparsecast_gpu)

# The streaming engine: residency policy (stream_plan) over the renderer's mechanism.
file(GLOB STREAM_SOURCES CONFIGURE_DEPENDS src/stream/*.cpp)
add_library(sparsecast_stream STATIC ${STREAM_SOURCES})
target_link_libraries(sparsecast_stream PUBLIC sparsecast_render sparsecast_io)

# The scene layer: the typed scene description, its CLI and JSON forms, loading, the device's
# choices and the renderer every command and the viewer draw through.
file(GLOB SCENE_SOURCES CONFIGURE_DEPENDS src/scene/*.cpp)
add_library(sparsecast_scene STATIC ${SCENE_SOURCES})
# convert: the in-place index of a Zarr input (convert/zarr_index), built when a scene needs it.
target_link_libraries(sparsecast_scene PUBLIC sparsecast_stream sparsecast_convert CLI11::CLI11)

file(GLOB APP_SOURCES CONFIGURE_DEPENDS src/app/*.cpp)
list(REMOVE_ITEM APP_SOURCES ${CMAKE_SOURCE_DIR}/src/app/main.cpp)
# The commands as a library, so that the scene-file fuzzer links the real scene parser.
add_library(sparsecast_app STATIC ${APP_SOURCES})
# The sweep measures error against the CPU oracle, so the app links the reference room.
target_link_libraries(sparsecast_app PUBLIC sparsecast_scene sparsecast_convert sparsecast_reference CLI11::CLI11)
# The viewer (`sparsecast view`): GLFW for the window, Dear ImGui for the panel, with ImGui's GLFW
# and Vulkan backends compiled from the sources Debian's libimgui-dev ships.
pkg_check_modules(GLFW IMPORTED_TARGET glfw3)
pkg_check_modules(IMGUI IMPORTED_TARGET imgui)
find_package(X11)
set(IMGUI_BACKENDS /usr/share/doc/libimgui-dev/examples/backends)
if(GLFW_FOUND AND IMGUI_FOUND AND X11_FOUND AND EXISTS ${IMGUI_BACKENDS}/imgui_impl_vulkan.cpp)
  file(GLOB VIEW_SOURCES CONFIGURE_DEPENDS src/view/*.cpp)
  add_library(sparsecast_view STATIC ${VIEW_SOURCES} ${IMGUI_BACKENDS}/imgui_impl_glfw.cpp
                                     ${IMGUI_BACKENDS}/imgui_impl_vulkan.cpp)
  target_include_directories(sparsecast_view PRIVATE /usr/include/imgui/backends)
  # Above the scene layer only; the view command registers itself in app's command table.
  target_link_libraries(sparsecast_view PUBLIC sparsecast_scene sparsecast_app PkgConfig::GLFW PkgConfig::IMGUI X11::X11)
  # ImGui's backends are not ours to warn about.
  set_source_files_properties(${IMGUI_BACKENDS}/imgui_impl_glfw.cpp ${IMGUI_BACKENDS}/imgui_impl_vulkan.cpp
                              PROPERTIES COMPILE_OPTIONS "-w")
  set(SPARSECAST_HAVE_VIEWER ON)
else()
  message(WARNING "sparsecast view is not built: needs libglfw3-dev, libimgui-dev and libx11-dev (tools/setup.sh)")
  set(SPARSECAST_HAVE_VIEWER OFF)
endif()

add_executable(sparsecast src/app/main.cpp)
target_link_libraries(sparsecast PRIVATE sparsecast_app)
if(SPARSECAST_HAVE_VIEWER)
  # Whole: its command registers itself through a static object that nothing else refers to.
  target_link_libraries(sparsecast PRIVATE "$<LINK_LIBRARY:WHOLE_ARCHIVE,sparsecast_view>")
endif()

install(TARGETS sparsecast RUNTIME DESTINATION bin)

if(SPARSECAST_FUZZ)
  add_subdirectory(tests/fuzz)
  # tools/test_hardening.sh runs the unit tests from this build: the libraries are compiled once,
  # with ASan + UBSan (and the fuzzer's coverage hooks, which a program without libFuzzer's main
  # leaves to the sanitizer runtime's defaults), for the unit tests and every fuzz target.
  if(SPARSECAST_BUILD_TESTS)
    enable_testing()
    add_subdirectory(tests)
  endif()
  return()
endif()

if(SPARSECAST_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# The Python module (python/CMakeLists.txt: skipped with a warning where Python or pybind11 is missing).
if(SPARSECAST_PYTHON)
  add_subdirectory(python)
endif()

# Benchmark helpers (not installed, not part of the product).
add_executable(sparsecast_upsample tools/upsample.cpp)
target_link_libraries(sparsecast_upsample PRIVATE sparsecast_io)
add_executable(sparsecast_bench_maps tools/bench_maps.cpp)
target_link_libraries(sparsecast_bench_maps PRIVATE sparsecast_render sparsecast_io)
