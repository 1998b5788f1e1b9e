find_package(GTest REQUIRED)
include(GoogleTest)

# Unit tests of the rooms without Vulkan.
add_executable(unit_tests test_core.cpp test_io.cpp test_reference.cpp test_scv.cpp test_readers.cpp test_vdb.cpp test_residency.cpp
                          test_hostile_core.cpp test_hostile_readers.cpp test_tiff_formats.cpp test_hostile_tiff.cpp
                          test_sample_codec.cpp test_zarr.cpp test_zarr_writer.cpp test_zarr_index.cpp test_distance_map.cpp test_cell_map.cpp
                          test_convert_bands.cpp test_scv_channels.cpp test_synth.cpp test_mpi_share.cpp)
target_link_libraries(unit_tests PRIVATE sparsecast_reference sparsecast_convert GTest::gtest_main)
target_compile_definitions(unit_tests PRIVATE SPARSECAST_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
gtest_discover_tests(unit_tests PROPERTIES LABELS "unit" DISCOVERY_TIMEOUT 60)

# The typed scene and its choices (no device: resolve_choices takes the device's traits).
add_executable(scene_tests test_scene.cpp test_channel_desc.cpp test_timeline.cpp test_overlay.cpp)
target_link_libraries(scene_tests PRIVATE sparsecast_scene GTest::gtest_main)
gtest_discover_tests(scene_tests PROPERTIES LABELS "unit" DISCOVERY_TIMEOUT 60)

# The C++/GLSL shared header: offsets in the compiled SPIR-V must equal offsetof in C++.
add_executable(layout_tests test_shared_layout.cpp)
add_dependencies(layout_tests sparsecast_shaders)
target_include_directories(layout_tests PRIVATE ${SHADER_OUT})
target_link_libraries(layout_tests PRIVATE sparsecast_render GTest::gtest_main)
gtest_discover_tests(layout_tests PROPERTIES LABELS "unit" DISCOVERY_TIMEOUT 60)

# GPU tests on the Vulkan device (lavapipe in CI), with the validation layer on.
add_executable(gpu_tests test_gpu_oracle.cpp test_ess.cpp test_sparse.cpp test_stability.cpp test_stream.cpp test_golden.cpp test_blend.cpp test_channels.cpp test_clip.cpp test_tile_cull.cpp test_opacity_table.cpp test_visible_runs.cpp test_neighbour_texels.cpp)
target_link_libraries(gpu_tests PRIVATE sparsecast_stream sparsecast_convert sparsecast_reference GTest::gtest_main)
target_compile_definitions(gpu_tests PRIVATE SPARSECAST_SOURCE_DIR="${CMAKE_SOURCE_DIR}")  # tests/golden
gtest_discover_tests(gpu_tests PROPERTIES LABELS "gpu" ENVIRONMENT "SPARSECAST_VALIDATION=1"
                     DISCOVERY_TIMEOUT 60)

# End-to-end tests of the sparsecast command.
add_executable(cli_tests test_cli.cpp test_scene_cli.cpp test_view_cli.cpp test_view_window_cli.cpp test_coverage_cli.cpp test_stream_cli.cpp test_hostile_cli.cpp test_outputs_cli.cpp test_nifti_cli.cpp test_zarr_cli.cpp test_zarr_export_cli.cpp test_hostile_inputs_cli.cpp test_one_picture_cli.cpp test_blend_cli.cpp test_channels_cli.cpp test_stream_channels_cli.cpp test_channel_files_cli.cpp test_clip_cli.cpp test_default_tf_cli.cpp test_inputs_cli.cpp test_movie_cli.cpp test_tiled_cli.cpp test_overlay_cli.cpp
                         test_http_cli.cpp test_mpi_cli.cpp test_zarr_inplace_cli.cpp test_synth_cli.cpp)
target_compile_definitions(cli_tests PRIVATE SPARSECAST_EXE="$<TARGET_FILE:sparsecast>"
                                             SPARSECAST_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                                             SPARSECAST_SHARED_DATA="${CMAKE_SOURCE_DIR}/../shared/data")
add_dependencies(cli_tests sparsecast)
if(SPARSECAST_HAVE_VIEWER)
  target_compile_definitions(cli_tests PRIVATE SPARSECAST_HAVE_VIEWER)
endif()
if(SPARSECAST_HAVE_MPI)
  target_compile_definitions(cli_tests PRIVATE SPARSECAST_HAVE_MPI)  # test_mpi_cli.cpp runs, else skips
endif()
target_link_libraries(cli_tests PRIVATE sparsecast_io nlohmann_json::nlohmann_json GTest::gtest_main)
gtest_discover_tests(cli_tests PROPERTIES LABELS "cli" DISCOVERY_TIMEOUT 60)

# The viewer's window-free parts (camera control, transfer-function model, replay files, saved
# scenes); its window is tested end to end under Xvfb in cli_tests (test_view_cli.cpp).
if(SPARSECAST_HAVE_VIEWER)
  add_executable(view_tests test_view.cpp test_channel_list.cpp)
  target_link_libraries(view_tests PRIVATE sparsecast_view GTest::gtest_main)
  gtest_discover_tests(view_tests PROPERTIES LABELS "unit" DISCOVERY_TIMEOUT 60)
endif()
