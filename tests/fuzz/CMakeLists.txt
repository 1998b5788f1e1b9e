# libFuzzer targets (clang only): cmake -DCMAKE_CXX_COMPILER=clang++ -DSPARSECAST_FUZZ=ON
foreach(target fuzz_scv_reader fuzz_nrrd_tiff fuzz_nifti_header fuzz_zarr fuzz_zarr_http)
  add_executable(${target} ${target}.cpp)
  target_link_libraries(${target} PRIVATE sparsecast_io)
  target_link_options(${target} PRIVATE -fsanitize=fuzzer)
endforeach()
# Structure-aware: edits the records of a real brick file and re-encodes them with valid CRCs.
add_executable(fuzz_scv_records fuzz_scv_records.cpp)
target_include_directories(fuzz_scv_records PRIVATE ${CMAKE_SOURCE_DIR}/tests)
target_link_libraries(fuzz_scv_records PRIVATE sparsecast_convert)
target_link_options(fuzz_scv_records PRIVATE -fsanitize=fuzzer)
# Scene, transfer-function and 2D transfer-function JSON through the real parsers.
add_executable(fuzz_scene_json fuzz_scene_json.cpp)
target_link_libraries(fuzz_scene_json PRIVATE sparsecast_scene)
target_link_options(fuzz_scene_json PRIVATE -fsanitize=fuzzer)
