# The cluster: frame logic and the processes' cores (transport-free), the codec at the wire's
# edge, and the ZeroMQ shells built on them.
add_library(rendasunder_cluster frame.cpp caches.cpp codec.cpp coordinator_core.cpp worker_core.cpp
  coordinator.cpp worker.cpp curve.cpp)
target_include_directories(rendasunder_cluster PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(rendasunder_cluster PUBLIC rendasunder_core rendasunder_proto cppzmq)

add_executable(rendasunder-coordinator coordinator_main.cpp)
target_link_libraries(rendasunder-coordinator PRIVATE rendasunder_cluster)
add_executable(rendasunder-worker worker_main.cpp)
target_link_libraries(rendasunder-worker PRIVATE rendasunder_cluster)
add_executable(rendasunder-keygen keygen_main.cpp)
target_link_libraries(rendasunder-keygen PRIVATE rendasunder_cluster)
add_executable(rendasunder-cluster cluster_main.cpp)
target_link_libraries(rendasunder-cluster PRIVATE rendasunder_core)

add_executable(rendasunder_cluster_tests frame_test.cpp codec_test.cpp cores_test.cpp fuzz_test.cpp)
target_link_libraries(rendasunder_cluster_tests PRIVATE rendasunder_cluster GTest::gtest_main)
include(GoogleTest)
gtest_discover_tests(rendasunder_cluster_tests DISCOVERY_TIMEOUT 60)
