add_executable(hilumi main.cc)
target_link_libraries(hilumi PRIVATE hilumi_math hilumi_transport CLI11::CLI11 nlohmann_json::nlohmann_json)
hilumi_strict_warnings(hilumi)
set_target_properties(hilumi PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
