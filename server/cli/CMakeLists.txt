add_executable(rendasunder-render render_main.cpp)
target_link_libraries(rendasunder-render PRIVATE rendasunder_core rendasunder_cluster
  nlohmann_json::nlohmann_json)
