# libFuzzer targets (clang only): cmake -DCMAKE_CXX_COMPILER=clang++ -DSPARSECAST_FUZZ=ON
foreach(target fuzz_scv_reader fuzz_nrrd_tiff)
  add_executable(${target} ${target}.cpp)
  target_link_libraries(${target} PRIVATE sparsecast_io)
  target_link_options(${target} PRIVATE -fsanitize=fuzzer)
endforeach()
