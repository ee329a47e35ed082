# The rendering core: no ZeroMQ and no protobuf here.
add_library(rendasunder_core
  bricks.cpp
  camera.cpp
  dynamic_resolution.cpp
  flight_path.cpp
  image.cpp
  load_balancer.cpp
  packet.cpp
  packet_avx2.cpp
  packet_avx512.cpp
  renderer.cpp
  transfer_function.cpp
  volume.cpp
)
# Each packet kernel is compiled for its instruction set alone and picked at run time
# (packet.cpp): AVX-512 where the CPU has it, else AVX2.
set_source_files_properties(packet_avx512.cpp PROPERTIES
  COMPILE_OPTIONS "-mavx512f;-mavx512bw;-mavx512dq;-mavx512vl;-mfma;-Wno-maybe-uninitialized;-Wno-uninitialized")
# (g++ 12 warns falsely inside its own AVX-512 headers, which use deliberately undefined values.)
set_source_files_properties(packet_avx2.cpp PROPERTIES
  COMPILE_OPTIONS "-mavx2;-mfma;-mf16c")
target_include_directories(rendasunder_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(rendasunder_core PRIVATE
  RENDASUNDER_FLIGHTPATH_DIR="${PROJECT_SOURCE_DIR}/flightpaths")
target_link_libraries(rendasunder_core
  PUBLIC OpenMP::OpenMP_CXX
  PRIVATE PNG::PNG PkgConfig::TURBOJPEG nlohmann_json::nlohmann_json)

add_executable(rendasunder_core_tests
  bricks_test.cpp
  camera_test.cpp
  dynamic_resolution_test.cpp
  features_test.cpp
  filter_test.cpp
  labels_test.cpp
  flight_path_test.cpp
  image_test.cpp
  load_balancer_test.cpp
  packet_test.cpp
  renderer_test.cpp
  transfer_function_test.cpp
  volume_test.cpp
)
target_link_libraries(rendasunder_core_tests PRIVATE rendasunder_core GTest::gtest_main)
target_compile_definitions(rendasunder_core_tests PRIVATE
  RENDASUNDER_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
include(GoogleTest)
gtest_discover_tests(rendasunder_core_tests DISCOVERY_TIMEOUT 60)
