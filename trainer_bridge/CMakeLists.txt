# The trainer bridge: everything after collection (docs/trainer-bridge.md). The library
# runs a round's steps; the DDS service (service.cc) waits for ready rounds.
find_package(nlohmann_json REQUIRED)
add_library(hilumi_trainer_bridge
  src/config.cc
  src/command.cc
  src/round_data.cc
  src/round_runner.cc)
target_include_directories(hilumi_trainer_bridge PUBLIC include)
target_link_libraries(hilumi_trainer_bridge
  PUBLIC hilumi_base hilumi_math hilumi_models nlohmann_json::nlohmann_json
  PRIVATE hilumi_config hilumi_dataset)
hilumi_strict_warnings(hilumi_trainer_bridge)
if(HILUMI_BUILD_TRANSPORT)
  target_sources(hilumi_trainer_bridge PRIVATE src/service.cc)
  target_link_libraries(hilumi_trainer_bridge PUBLIC hilumi_transport hilumi_msg
                        PRIVATE hilumi_coordinator)
endif()

if(HILUMI_BUILD_TESTS)
  # The round tests train real (small) models: about 10 s each here, 40-60 s under ASan.
  hilumi_add_gtest(hilumi_trainer_bridge_test TIMEOUT 600
    SOURCES test/round_data_test.cc test/command_test.cc test/round_runner_test.cc
    LIBS hilumi_trainer_bridge hilumi_sim hilumi_dataset hilumi_config)
  target_compile_definitions(hilumi_trainer_bridge_test
                             PRIVATE HILUMI_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
