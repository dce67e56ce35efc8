find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
add_library(hilumi_cli_lib command.cc score_energy.cc progress.cc plot.cc dataset_commands.cc sim_commands.cc
                           train_commands.cc score_episode.cc
                           score_calibrate.cc)
target_include_directories(hilumi_cli_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hilumi_cli_lib
  PUBLIC hilumi_math hilumi_dataset hilumi_sim hilumi_models nlohmann_json::nlohmann_json
         CLI11::CLI11
  PRIVATE opencv_core opencv_imgproc opencv_imgcodecs)
hilumi_strict_warnings(hilumi_cli_lib)
if(HILUMI_BUILD_TRANSPORT)
  target_sources(hilumi_cli_lib PRIVATE pool_commands.cc coordinator_commands.cc
                                        station_commands.cc bridge_commands.cc demo_command.cc
                                        demo_report.cc)
  target_link_libraries(hilumi_cli_lib PUBLIC hilumi_inference hilumi_config hilumi_coordinator
                                              hilumi_stations hilumi_trainer_bridge)
  target_compile_definitions(hilumi_cli_lib PUBLIC HILUMI_WITH_TRANSPORT)
endif()

add_executable(hilumi main.cc)
target_link_libraries(hilumi PRIVATE hilumi_cli_lib CLI11::CLI11)
hilumi_strict_warnings(hilumi)
# build/hilumi, the path the README uses.
set_target_properties(hilumi PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_cli_test SOURCES test/score_energy_test.cc test/plot_test.cc
                   LIBS hilumi_cli_lib opencv_imgcodecs)
  # The binary against an independent implementation (numpy, rotation matrices).
  add_test(NAME cli.score_energy_matches_independent_numpy
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/test/check_score_energy.py
                   $<TARGET_FILE:hilumi>)
  set_tests_properties(cli.score_energy_matches_independent_numpy PROPERTIES TIMEOUT 120
                       LABELS integration)
  add_test(NAME cli.score_energy_refuses_bad_input
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test/check_score_energy_refusals.sh
                   $<TARGET_FILE:hilumi> ${CMAKE_CURRENT_BINARY_DIR}/score_energy_refusals)
  set_tests_properties(cli.score_energy_refuses_bad_input PROPERTIES TIMEOUT 120
                       LABELS integration)
  add_test(NAME cli.help_lists_every_subcommand
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test/check_help.sh $<TARGET_FILE:hilumi>)
  set_tests_properties(cli.help_lists_every_subcommand PROPERTIES TIMEOUT 60 LABELS integration)
  add_test(NAME cli.data_commands_refuse_bad_input
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test/check_data_refusals.sh $<TARGET_FILE:hilumi>
                   ${CMAKE_CURRENT_BINARY_DIR}/data_refusals)
  set_tests_properties(cli.data_commands_refuse_bad_input PROPERTIES TIMEOUT 120
                       LABELS integration)
  if(HILUMI_BUILD_TRANSPORT)
    target_sources(hilumi_cli_test PRIVATE test/demo_report_test.cc)
    add_test(NAME cli.serve_and_query_as_a_user_runs_them
             COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test/check_serve.sh $<TARGET_FILE:hilumi>
                     ${CMAKE_CURRENT_BINARY_DIR}/serve_check)
    set_tests_properties(cli.serve_and_query_as_a_user_runs_them PROPERTIES TIMEOUT 120
                         LABELS integration)
    add_test(NAME cli.coordinator_and_admin_as_a_user_runs_them
             COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test/check_coordinator.sh $<TARGET_FILE:hilumi>
                     ${CMAKE_CURRENT_BINARY_DIR}/coordinator_check)
    set_tests_properties(cli.coordinator_and_admin_as_a_user_runs_them PROPERTIES TIMEOUT 120
                         LABELS integration)
  endif()
endif()
