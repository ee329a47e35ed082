# The cluster's frame logic, transport-free: planning, tiles between workers, composition; and the
# codec, the one file that converts between wire types and core structs.
add_library(rendasunder_cluster frame.cpp codec.cpp)
target_include_directories(rendasunder_cluster PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(rendasunder_cluster PUBLIC rendasunder_core rendasunder_proto)

add_executable(rendasunder_cluster_tests frame_test.cpp codec_test.cpp)
target_link_libraries(rendasunder_cluster_tests PRIVATE rendasunder_cluster GTest::gtest_main)
include(GoogleTest)
gtest_discover_tests(rendasunder_cluster_tests DISCOVERY_TIMEOUT 60)
